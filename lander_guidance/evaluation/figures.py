"""The report's figures (PNG): optimal control profiles, the DNN against the optimal control along one
landing, and DNN-driven trajectories from the generalisation areas A1 and A2.

Each figure has a pure ``*_data`` function returning the arrays drawn (tested), and a ``plot_*`` one that
draws them.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from lander_guidance.evaluation.closed_loop import LoopSettings, fly
from lander_guidance.evaluation.metrics import evaluate_landing
from lander_sim.problems import AREA_LEVELS, Problem


def _pyplot():
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + '.tmp.png')
    fig.tight_layout()
    fig.savefig(tmp, dpi=110)
    _pyplot().close(fig)
    tmp.replace(path)
    return path


def control_profiles(*, times: np.ndarray, controls: np.ndarray, trajectory: np.ndarray,
                     count: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """The first ``count`` trajectories of a split as (t [s] (K,), u (K, m)), in their stored order."""
    profiles = []
    for number in np.unique(trajectory)[:count]:
        rows = trajectory == number
        profiles.append((times[rows], controls[rows]))
    return profiles


def plot_control_profiles(*, path: str | Path, problem: Problem,
                          profiles: list[tuple[np.ndarray, np.ndarray]]) -> Path:
    """PNG: each control of a few optimal trajectories against time (the paper's control-profile figure)."""
    plt = _pyplot()
    model = problem.model
    fig, axes = plt.subplots(1, model.n_control, figsize=(5 * model.n_control, 3.8))
    for i, (name, unit) in enumerate(zip(model.control_names, model.control_units)):
        for t, u in profiles:
            axes[i].plot(t, u[:, i], lw=1.2)
        axes[i].set_xlabel('t [s]')
        axes[i].set_ylabel(f'{name} [{unit}]')
        axes[i].set_title(f'{problem.name}: optimal {name}(t), {len(profiles)} trajectories')
    return _save(fig, path)


@dataclass(kw_only=True)
class DnnAgainstOptimal:
    """One landing from ``initial_state``: the optimal extremal (dense), the DNN's prediction on its states,
    and the DNN-driven flight."""

    optimal_times: np.ndarray  # (K,) [s]
    optimal_states: np.ndarray  # (K, n) SI
    optimal_controls: np.ndarray  # (K, m)
    predicted_controls: np.ndarray  # (K, m): the policy on the optimal states
    dnn_times: np.ndarray  # (J+1,) [s]
    dnn_states: np.ndarray  # (J+1, n)
    dnn_controls: np.ndarray  # (J, m), held on [t_j, t_j+1)
    end_reason: str


def dnn_against_optimal(*, problem: Problem, policy: Callable[[np.ndarray], np.ndarray], solver,
                        initial_state: np.ndarray, settings: LoopSettings | None = None) -> DnnAgainstOptimal | None:
    """The data of the figure; None when the optimal solve from ``initial_state`` is not accepted."""
    optimal = solver.solve(initial_state=initial_state)
    if solver.criteria.rejects(optimal) is not None:
        return None
    dense = solver.dense_trajectory(optimal)
    times, rows, _ = dense
    n = problem.model.n_state
    states = rows[:, :n]
    run = fly(problem=problem, policy=policy, initial_state=initial_state, settings=settings)
    return DnnAgainstOptimal(optimal_times=times, optimal_states=states,
                             optimal_controls=solver.dense_controls(optimal, dense),
                             predicted_controls=problem.model.clip_control(np.asarray(policy(states))),
                             dnn_times=run.times, dnn_states=run.states, dnn_controls=run.controls,
                             end_reason=run.end_reason)


def plot_dnn_against_optimal(*, path: str | Path, problem: Problem, data: DnnAgainstOptimal) -> Path:
    """PNG: the (x, z) paths, then each control: optimal, the DNN on the optimal states, the DNN-driven one."""
    plt = _pyplot()
    model = problem.model
    x, z = model.state_names.index('x'), model.state_names.index('z')
    fig, axes = plt.subplots(1, 1 + model.n_control, figsize=(5 + 4.6 * model.n_control, 4.0))
    axes[0].plot(data.optimal_states[:, x], data.optimal_states[:, z], 'k--', lw=1.5, label='optimal')
    axes[0].plot(data.dnn_states[:, x], data.dnn_states[:, z], lw=1.5, label=f'DNN-driven ({data.end_reason})')
    axes[0].plot([0], [0], 'k*', ms=9)
    axes[0].set_xlabel('x [m]')
    axes[0].set_ylabel('z [m]')
    axes[0].set_title(f'{problem.name}: trajectory')
    axes[0].legend()
    for i, name in enumerate(model.control_names):
        ax = axes[1 + i]
        ax.plot(data.optimal_times, data.optimal_controls[:, i], 'k--', lw=1.5, label='optimal u*(x*(t))')
        ax.plot(data.optimal_times, data.predicted_controls[:, i], lw=1.2, label='DNN on x*(t)')
        ax.step(data.dnn_times[:-1], data.dnn_controls[:, i], where='post', lw=1.0, alpha=0.8,
                label='DNN-driven')
        ax.set_xlabel('t [s]')
        ax.set_ylabel(name)
        ax.set_title(f'{name}(t)')
        ax.legend(fontsize=8)
    return _save(fig, path)


@dataclass(kw_only=True)
class AreaFlight:
    """A DNN-driven flight from an initial area: its (x, z) path and whether it entered the target region."""

    area: str
    path: np.ndarray  # (J+1, 2): x, z [m]
    success: bool


def area_flights(*, problem: Problem, policy: Callable[[np.ndarray], np.ndarray],
                 states_by_area: dict[str, np.ndarray]) -> list[AreaFlight]:
    """Fly ``policy`` from each state of each area (with the area's episode limits)."""
    model = problem.model
    x, z = model.state_names.index('x'), model.state_names.index('z')
    flights = []
    for area, states in states_by_area.items():
        settings = LoopSettings(limits=problem.extended_limits(AREA_LEVELS[area]))
        for state in states:
            run = fly(problem=problem, policy=policy, initial_state=state, settings=settings)
            evaluation = evaluate_landing(problem=problem, times=run.times, states=run.states, controls=run.controls)
            flights.append(AreaFlight(area=area, path=run.states[:, [x, z]], success=evaluation.success))
    return flights


def plot_area_flights(*, path: str | Path, problem: Problem, flights: list[AreaFlight]) -> Path:
    """PNG: one panel per area, the (x, z) paths, successes in blue and failures in red, the area's box (the view
    is the area and the target: a path that flies off leaves it)."""
    plt = _pyplot()
    areas = list(dict.fromkeys(flight.area for flight in flights))
    model = problem.model
    x, z = model.state_names.index('x'), model.state_names.index('z')
    fig, axes = plt.subplots(1, len(areas), figsize=(5.5 * len(areas), 4.5), squeeze=False)
    for ax, area in zip(axes[0], areas):
        mine = [flight for flight in flights if flight.area == area]
        for flight in mine:
            ax.plot(flight.path[:, 0], flight.path[:, 1], color='tab:blue' if flight.success else 'tab:red',
                    lw=0.9, alpha=0.8)
        for level, style in ((AREA_LEVELS[area], '-'), (AREA_LEVELS[area] - 1, ':')):
            lower, upper = problem.extended_area(level)
            ax.plot([lower[x], upper[x], upper[x], lower[x], lower[x]],
                    [lower[z], lower[z], upper[z], upper[z], lower[z]], 'k' + style, lw=0.8)
        ax.plot([0], [0], 'k*', ms=9)
        lower, upper = problem.extended_area(AREA_LEVELS[area])  # the view: the area and the target, not a fly-away
        span_x, span_z = upper[x] - lower[x], upper[z] - min(lower[z], 0.0)
        ax.set_xlim(lower[x] - 0.1 * span_x, upper[x] + 0.1 * span_x)
        ax.set_ylim(min(lower[z], 0.0) - 0.1 * span_z, upper[z] + 0.1 * span_z)
        landed = sum(flight.success for flight in mine)
        ax.set_title(f'{problem.name} from {area}: {landed} of {len(mine)} landed (blue; red: failed)')
        ax.set_xlabel('x [m]')
        ax.set_ylabel('z [m]')
    return _save(fig, path)
