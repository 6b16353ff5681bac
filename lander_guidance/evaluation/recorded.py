"""Evaluation of a landing recorded to MCAP, with the same figures as the offline evaluation."""
from __future__ import annotations

import numpy as np

from lander_guidance.evaluation.metrics import LandingEvaluation, evaluate_landing
from lander_guidance.optimal.solution import OptimalSolution
from lander_sim.problems import Problem


def controls_on_state_grid(*, state_times: np.ndarray, control_times: np.ndarray, controls: np.ndarray,
                           tolerance_s: float = 1e-6) -> np.ndarray:
    """The control answering each state (matched by stamp); the last control held where one is missing."""
    matched = np.empty((state_times.shape[0] - 1, controls.shape[1]))
    last = None
    order = np.argsort(control_times, kind='stable')
    times, values = control_times[order], controls[order]
    for k, t in enumerate(state_times[:-1]):
        j = np.searchsorted(times, t - tolerance_s)
        if j < times.shape[0] and abs(times[j] - t) <= tolerance_s:
            last = values[j]
        if last is None:
            raise ValueError(f'no control recorded for the state at t = {t:.3f} s')
        matched[k] = last
    return matched


def evaluate_recording(*, problem: Problem, record, optimal: OptimalSolution | None,
                       optimal_dense) -> LandingEvaluation:
    """Evaluate a ``RunRecord`` (from ``read_run``): states as published, controls matched by stamp."""
    states = np.asarray(record.states, dtype=float)
    names = tuple(record.state_names)
    if names and names != tuple(problem.model.state_names):
        raise ValueError(f'recorded state names {names} are not those of {problem.name}')
    controls = controls_on_state_grid(state_times=record.state_times, control_times=record.control_times,
                                      controls=record.controls)
    return evaluate_landing(problem=problem, times=np.asarray(record.state_times), states=states,
                            controls=controls, optimal=optimal, optimal_dense=optimal_dense)
