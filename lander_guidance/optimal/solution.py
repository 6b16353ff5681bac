"""The result of an indirect solve: the trajectory, its costates, and how well it satisfies the conditions."""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from lander_sim.problems import Problem


@dataclass(kw_only=True)
class OptimalSolution:
    """An extremal of one problem from one initial state.

    SI: ``initial_state``, ``final_time`` [s], ``times`` [s], ``states``, and ``cost`` = ∫L dt with t in
    seconds. Model units (the solver's, ``LandingModel``): ``nodes`` (the state-costate values at the
    multiple-shooting nodes t_k = k t_f / N, row 0 is (x0, λ0)), ``costates``, and every error figure.
    ``times``/``states``/``costates``/``controls`` are samples uniform in time, t_i = i t_f / P
    (i = 0..P-1). ``alpha`` is the homotopy parameter the extremal solves.
    """

    problem: str
    converged: bool
    message: str
    initial_state: np.ndarray
    final_time: float
    nodes: np.ndarray
    iterations: int
    jacobian_evaluations: int = 0
    alpha: float = float('nan')
    cost: float = float('nan')
    times: np.ndarray | None = None
    states: np.ndarray | None = None
    costates: np.ndarray | None = None
    controls: np.ndarray | None = None
    final_state_error: float = float('nan')
    max_state_defect: float = float('nan')
    max_costate_defect: float = float('nan')
    max_abs_hamiltonian: float = float('nan')
    transversality_error: float = 0.0  # max |λ_i(t_f)| over the free final states
    solve_time_s: float = float('nan')
    jacobian: np.ndarray | None = field(default=None, repr=False, compare=False)  # the last Newton Jacobian
    # an extremal over arcs: its last Jacobian of the arc shooting's residual in (λ0, durations)
    arc_jacobian: np.ndarray | None = field(default=None, repr=False, compare=False)
    arcs: tuple | None = None  # an extremal with a singular arc: its arcs (``singular.Arc``), in time order

    @property
    def costate0(self) -> np.ndarray:
        n = self.initial_state.shape[0]
        return self.nodes[0, n:]

    def summary(self) -> dict:
        """JSON-ready figures of the solve."""
        return {
            'problem': self.problem,
            'converged': bool(self.converged),
            'message': self.message,
            'initial_state': [float(v) for v in self.initial_state],
            'tf': float(self.final_time),
            'cost': float(self.cost),
            'lambda0': [float(v) for v in self.costate0],
            'final_state_error': float(self.final_state_error),
            'max_state_defect': float(self.max_state_defect),
            'max_costate_defect': float(self.max_costate_defect),
            'max_abs_hamiltonian': float(self.max_abs_hamiltonian),
            'transversality_error': float(self.transversality_error),
            'alpha': float(self.alpha),
            'iterations': int(self.iterations),
            'jacobian_evaluations': int(self.jacobian_evaluations),
            'solve_time_s': float(self.solve_time_s),
            **({'arcs': [arc.as_dict() for arc in self.arcs]} if self.arcs else {}),
        }


def tail_solution(*, problem: Problem, solution: OptimalSolution, dense: tuple, index: int) -> OptimalSolution:
    """The extremal ``solution`` from its dense point ``index`` on (``dense`` = its dense trajectory: times [s],
    rows of (x SI, λ), ∫L): its own first state, the nodes of its multiple shooting resampled on the tail, and
    for an extremal with arcs the arcs that remain, shifted to start at 0."""
    model = problem.model
    n, segments = model.n_state, solution.nodes.shape[0]
    times, rows, _ = dense
    start, final_time = float(times[index]), float(solution.final_time)
    node_times = start + np.arange(segments) * ((final_time - start) / segments)
    resampled = np.column_stack([np.interp(node_times, times, rows[:, j]) for j in range(rows.shape[1])])
    nodes = np.hstack((model.to_model_units(resampled[:, :n]), resampled[:, n:]))
    arcs = None
    if solution.arcs:
        arcs = tuple(replace(arc, start_s=max(arc.start_s - start, 0.0), end_s=arc.end_s - start)
                     for arc in solution.arcs if arc.end_s > start)
    return OptimalSolution(problem=solution.problem, converged=True, message='tail', initial_state=rows[index, :n],
                           final_time=final_time - start, nodes=nodes, iterations=0, alpha=solution.alpha,
                           arcs=arcs)
