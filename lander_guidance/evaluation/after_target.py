"""What the network does once the target is reached (paper, "behaviour after the target"): hover or oscillate.

A DNN-driven run from a given state goes on for ``hold_s`` after it first enters the success region. Measured
from that entry: the position error over time, how long the state stays inside the tolerances, the commanded
thrust against the weight m·g (the ratio a hover needs is 1; the landers' mass drops while they hold), and the
mass spent.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lander_guidance.evaluation.closed_loop import LoopRun, LoopSettings, fly
from lander_sim.problems import Problem


@dataclass(kw_only=True)
class AfterTarget:
    """Figures after the first entry into the success region; times in s, distances in m, m/s."""

    entered_at_s: float | None
    observed_s: float
    held_s: float  # from the entry until the state first leaves the success region (or the end of the run)
    position_error_max_m: float | None
    position_error_final_m: float | None
    speed_max_m_s: float | None
    thrust_to_weight_mean: float | None  # c1 u1 / (m g), averaged over the control periods after the entry
    thrust_to_weight_min: float | None
    thrust_to_weight_max: float | None
    mass_spent_kg: float | None  # None for a model without a mass state


def thrust_to_weight(*, problem: Problem, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
    """c1 u1 / (m g) per control period: the state's mass where the model has one, else its fixed mass."""
    model = problem.model
    parameters = model.parameters
    mass = (states[:, model.state_names.index('m')] if 'm' in model.state_names
            else np.full(states.shape[0], parameters['mass_kg']))
    return parameters['c1_N'] * controls[:, 0] / (mass * parameters['gravity_m_s2'])


def measure_after_target(*, problem: Problem, run: LoopRun) -> AfterTarget:
    """The figures of ``run`` after it first enters the success region (all None but times if it never does)."""
    inside = np.array([problem.in_success_region(x) for x in run.states])
    observed = float(run.times[-1])
    if not inside.any():
        return AfterTarget(entered_at_s=None, observed_s=observed, held_s=0.0, position_error_max_m=None,
                           position_error_final_m=None, speed_max_m_s=None, thrust_to_weight_mean=None,
                           thrust_to_weight_min=None, thrust_to_weight_max=None, mass_spent_kg=None)
    entry = int(np.argmax(inside))
    left = np.nonzero(~inside[entry:])[0]
    exit_index = entry + int(left[0]) if left.size else len(inside) - 1
    distances = problem.target_distances(run.states[entry:])
    ratio = thrust_to_weight(problem=problem, states=run.states[entry:-1], controls=run.controls[entry:])
    mass = problem.model.state_names.index('m') if 'm' in problem.model.state_names else None
    return AfterTarget(
        entered_at_s=float(run.times[entry]), observed_s=observed - float(run.times[entry]),
        held_s=float(run.times[exit_index] - run.times[entry]),
        position_error_max_m=float(distances[:, 0].max()), position_error_final_m=float(distances[-1, 0]),
        speed_max_m_s=float(distances[:, 1].max()),
        thrust_to_weight_mean=float(ratio.mean()) if ratio.size else None,
        thrust_to_weight_min=float(ratio.min()) if ratio.size else None,
        thrust_to_weight_max=float(ratio.max()) if ratio.size else None,
        mass_spent_kg=None if mass is None else float(run.states[entry, mass] - run.states[-1, mass]),
    )


def fly_and_hold(*, problem: Problem, policy, initial_state: np.ndarray, hold_s: float) -> LoopRun:
    """A DNN-driven run that goes on ``hold_s`` after entering the success region (time limit widened)."""
    limits = problem.episode_limits
    limits = dataclasses.replace(limits, after_target_s=hold_s, time_limit_s=limits.time_limit_s + hold_s)
    return fly(problem=problem, policy=policy, initial_state=initial_state, settings=LoopSettings(limits=limits))


def plot_after_target(*, path: str | Path, problem: Problem, run: LoopRun, figures: AfterTarget) -> Path:
    """PNG: position error and speed over time, and the thrust against the weight, from the entry on."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    distances = problem.target_distances(run.states)
    ratio = thrust_to_weight(problem=problem, states=run.states[:-1], controls=run.controls)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    axes[0].semilogy(run.times, np.maximum(distances[:, 0], 1e-6), label='|r| [m]')
    axes[0].semilogy(run.times, np.maximum(distances[:, 1], 1e-6), label='|v| [m/s]')
    axes[0].axhline(problem.tolerances.position_m, color='k', ls=':', label='position tolerance')
    axes[1].step(run.times[:-1], ratio, where='post', label='c1 u1 / (m g)')
    axes[1].axhline(1.0, color='k', ls=':', label='hover (= 1)')
    for ax in axes:
        if figures.entered_at_s is not None:
            ax.axvline(figures.entered_at_s, color='g', ls='--', label='target entered')
        ax.set_xlabel('t [s]')
        ax.legend()
    axes[0].set_title(f'{problem.name}: distance to the target')
    axes[1].set_title(f'{problem.name}: thrust against weight')
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
