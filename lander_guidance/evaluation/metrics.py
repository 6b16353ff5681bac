"""The paper's evaluation of a DNN-driven trajectory: success, x_f, distances, optimality.

- success: some state of the run lies in the tolerance region (|r| ≤ τr, |v| ≤ τv, |θ| ≤ τθ);
- x_f: the state closest to the target, distance measured in tolerance units;
- optimality: relative error of the DNN cost up to its first entry into the tolerance region (a run that
  never enters: up to x_f) against the optimal cost up to the time where the optimal trajectory is at the
  same tolerance-units distance from the target. Taken at the entry, not at x_f: after the entry the run
  goes on (``after_target_s``), and a vehicle that hovers and drifts closer meanwhile would otherwise be
  charged for its hover.

Beyond the paper (whose state space has no ground), the first crossing of the landing plane z = 0 is
evaluated as a touchdown: a soft touchdown has |x|, |v| and |θ| within the tolerances at that instant
(state interpolated linearly between samples).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from lander_guidance.optimal.solution import OptimalSolution
from lander_sim.problems import Problem


@dataclass(kw_only=True)
class LandingEvaluation:
    """Figures of one landing; distances in m, m/s, rad (``theta_deg`` in degrees); errors as fractions."""

    success: bool
    final_index: int
    final_time: float
    final_state: list[float]
    distance_tolerance_units: float
    distance_r: float
    distance_v: float
    distance_theta: float
    distance_omega: float | None  # rad/s, None where the model has no angular rate state
    cost: float
    optimal_cost: float | None
    optimal_cost_full: float | None
    optimality_error: float | None
    touchdown_time: float | None
    touchdown_state: list[float] | None
    soft_touchdown: bool

    def as_dict(self) -> dict:
        out = asdict(self)
        out['distance_theta_deg'] = float(np.degrees(self.distance_theta))
        out['distance_omega_deg_s'] = None if self.distance_omega is None else float(np.degrees(self.distance_omega))
        return out


def optimal_cost_to_distance(*, problem: Problem, times: np.ndarray, states: np.ndarray,
                             cumulative_cost: np.ndarray, distance: float) -> float:
    """∫L dt along a dense optimal trajectory up to the first time it is ``distance`` (tolerance units)
    from the target, interpolated linearly between grid points; the full cost if it never gets farther."""
    d = problem.tolerance_units_distance(states)
    inside = np.nonzero(d <= distance)[0]
    if inside.size == 0:
        return float(cumulative_cost[-1])
    i = int(inside[0])
    if i == 0:
        return 0.0
    w = (d[i - 1] - distance) / (d[i - 1] - d[i])
    return float(cumulative_cost[i - 1] + w * (cumulative_cost[i] - cumulative_cost[i - 1]))


def first_touchdown(*, problem: Problem, times: np.ndarray, states: np.ndarray) -> tuple[float, np.ndarray] | None:
    """Time and state of the first crossing of altitude 0 from above (linear interpolation), or None."""
    z = states[:, problem.model.altitude_index]
    below = np.nonzero(z <= 0.0)[0]
    if below.size == 0:
        return None
    i = int(below[0])
    if i == 0:
        return float(times[0]), states[0]
    w = z[i - 1] / (z[i - 1] - z[i])
    return float(times[i - 1] + w * (times[i] - times[i - 1])), states[i - 1] + w * (states[i] - states[i - 1])


def evaluate_landing(*, problem: Problem, times: np.ndarray, states: np.ndarray, controls: np.ndarray,
                     optimal: OptimalSolution | None = None,
                     optimal_dense: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> LandingEvaluation:
    """Evaluate one run: ``controls[k]`` held on [times[k], times[k+1]) (zero-order hold).

    Distances are those of x_f, the state closest to the target over the whole run. The optimality error is
    the relative excess of the run's cost up to its first entry into the success region over the optimal
    trajectory's cost up to the same distance from the target (tolerance units; the paper's "optimality
    bounds"); a run that never enters is costed to x_f.

    ``optimal_dense`` = (times, state-costate rows, ∫L dt) of the optimal trajectory from the same initial
    state (see ``MultipleShooting.dense_trajectory``); without it no optimality is computed.
    """
    states = np.asarray(states, dtype=float)
    distances = problem.tolerance_units_distance(states)
    final_index = int(np.argmin(distances))
    inside = [i for i, x in enumerate(states) if problem.in_success_region(x)]
    success = bool(inside)
    groups = problem.target_distances(states[final_index])
    # the cost is taken to the first entry into the success region (without it, to the closest approach): what
    # the vehicle does afterwards (hovering, drifting closer while it holds) is not part of the landing
    cost_index = inside[0] if inside else final_index
    held = np.diff(times[:cost_index + 1])
    cost = float(np.sum(problem.running_cost(controls[:cost_index]) * held)) if cost_index else 0.0
    optimal_cost = optimality = full = None
    if optimal is not None and optimal.converged and optimal_dense is not None:
        dense_times, dense_rows, dense_cost = optimal_dense
        n = problem.model.n_state
        optimal_cost = optimal_cost_to_distance(problem=problem, times=dense_times, states=dense_rows[:, :n],
                                                cumulative_cost=dense_cost,
                                                distance=float(distances[cost_index]))
        full = float(optimal.cost)
        optimality = (cost - optimal_cost) / optimal_cost if optimal_cost > 0 else None
    touchdown = first_touchdown(problem=problem, times=times, states=states)
    soft = touchdown is not None and problem.in_success_region(touchdown[1])
    return LandingEvaluation(
        touchdown_time=touchdown[0] if touchdown else None,
        touchdown_state=[float(v) for v in touchdown[1]] if touchdown else None,
        soft_touchdown=bool(soft),
        success=bool(success), final_index=final_index, final_time=float(times[final_index]),
        final_state=[float(v) for v in states[final_index]],
        distance_tolerance_units=float(distances[final_index]),
        distance_r=float(groups[0]), distance_v=float(groups[1]), distance_theta=float(groups[2]),
        distance_omega=float(groups[3]) if groups.shape[0] > 3 else None,
        cost=cost, optimal_cost=optimal_cost, optimal_cost_full=full, optimality_error=optimality,
    )
