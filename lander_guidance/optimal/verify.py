"""Independent check of an extremal: re-integrate each segment with an adaptive high-order method."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from lander_guidance.optimal.solution import OptimalSolution
from lander_sim.problems import Problem


@dataclass(frozen=True, kw_only=True)
class ReferenceCheck:
    """Errors of a solution under an independent integrator (model units)."""

    final_state_error: float
    max_state_defect: float
    max_relative_costate_defect: float
    max_abs_hamiltonian: float
    transversality_error: float  # max |λ_i(t_f)| over the free final states


def reference_check(*, problem: Problem, solution: OptimalSolution, rtol: float = 1e-12,
                    atol: float = 1e-12, points_per_segment: int = 5) -> ReferenceCheck:
    """Integrate every shooting segment from its node with DOP853 (tight tolerances, plain-Python
    right-hand side, no event handling) and measure the defects, the terminal miss and |H|; an extremal
    with arcs (``solution.arcs``) is integrated arc by arc from t = 0 (``arc_reference_check``)."""
    if solution.arcs:
        return arc_reference_check(problem=problem, solution=solution, rtol=rtol, atol=atol)
    model = problem.model
    alpha = problem.alpha if solution.alpha != solution.alpha else solution.alpha
    n = model.n_state
    segments = solution.nodes.shape[0]
    h = solution.final_time / model.time_scale_s / segments

    def rhs(_t, y):
        out = np.empty_like(y)
        model.augmented_rhs(y, alpha, out)
        return out

    ends, hamiltonians = [], []
    u = np.empty(model.n_control)
    for seg in range(segments):
        times = np.linspace(0.0, h, points_per_segment + 1)
        result = solve_ivp(rhs, (0.0, h), solution.nodes[seg], method='DOP853', rtol=rtol, atol=atol,
                           t_eval=times)
        ends.append(result.y[:, -1])
        for y in result.y.T:
            model.optimal_control(y, alpha, u)
            hamiltonians.append(model.hamiltonian(y, u, alpha))
    ends = np.array(ends)
    defects = ends[:-1] - solution.nodes[1:]
    scale = max(1.0, float(np.abs(solution.nodes[:, n:]).max()))
    fixed, free = list(model.fixed_final_indices), list(model.free_final_indices)
    return ReferenceCheck(
        final_state_error=float(np.abs(ends[-1, fixed] - model.fixed_target_model_units).max()),
        transversality_error=float(np.abs(ends[-1, [n + i for i in free]]).max(initial=0.0)),
        max_state_defect=float(np.abs(defects[:, :n]).max(initial=0.0)),
        max_relative_costate_defect=float(np.abs(defects[:, n:]).max(initial=0.0)) / scale,
        max_abs_hamiltonian=float(np.abs(hamiltonians).max()),
    )


def arc_reference_check(*, problem: Problem, solution: OptimalSolution, rtol: float = 1e-12, atol: float = 1e-12,
                        points_per_arc: int = 20) -> ReferenceCheck:
    """Integrate an extremal with arcs from (x, λ)(0), each arc under its own control (``ArcShooting.control``:
    its bound, or the model's singular law), with DOP853 on the plain-Python ``rhs_with_control`` (not the
    solver's RK4), and measure the terminal miss and |H| (no inner nodes: no defects)."""
    from lander_guidance.optimal.singular import ArcShooting

    model = problem.model
    shooting = ArcShooting.for_solution(problem=problem, solution=solution)
    n = model.n_state
    y = np.asarray(solution.nodes[0], dtype=float)
    hamiltonians = []
    for arc in solution.arcs:
        duration = (arc.end_s - arc.start_s) / model.time_scale_s

        def rhs(_t, state, mode=arc.mode):
            out = np.empty_like(state)
            model.rhs_with_control(state, shooting.control(state, mode), 1.0, out)
            return out

        result = solve_ivp(rhs, (0.0, duration), y, method='DOP853', rtol=rtol, atol=atol,
                           t_eval=np.linspace(0.0, duration, points_per_arc + 1))
        hamiltonians += [model.hamiltonian(row, shooting.control(row, arc.mode), 1.0) for row in result.y.T]
        y = result.y[:, -1]
    fixed, free = list(model.fixed_final_indices), list(model.free_final_indices)
    return ReferenceCheck(final_state_error=float(np.abs(y[fixed] - model.fixed_target_model_units).max()),
                          transversality_error=float(np.abs(y[[n + i for i in free]]).max(initial=0.0)),
                          max_state_defect=0.0, max_relative_costate_defect=0.0,
                          max_abs_hamiltonian=float(np.abs(hamiltonians).max()))
