"""One-call indirect solves: cold start (direct transcription -> costate guess -> shooting) and warm start."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lander_guidance.optimal.shooting import MultipleShooting, ShootingConfig, ShootingGuess
from lander_guidance.optimal.solution import OptimalSolution
from lander_guidance.problems import Problem


@dataclass(frozen=True, kw_only=True)
class AcceptanceCriteria:
    """What a solution must satisfy before it is used or stored (problem units: m, m/s, rad)."""

    final_state_error: float = 1e-6
    state_defect: float = 1e-6
    relative_costate_defect: float = 1e-6
    hamiltonian: float = 1e-6

    def rejects(self, solution: OptimalSolution) -> str | None:
        """None when ``solution`` passes, else the first failed criterion."""
        if not solution.converged:
            return f'not converged: {solution.message}'
        scale = max(1.0, float(np.abs(solution.nodes[:, solution.initial_state.shape[0]:]).max()))
        checks = (
            ('final-state error', solution.final_state_error, self.final_state_error),
            ('state defect', solution.max_state_defect, self.state_defect),
            ('costate defect', solution.max_costate_defect / scale, self.relative_costate_defect),
            ('|H|', solution.max_abs_hamiltonian, self.hamiltonian),
        )
        for name, value, limit in checks:
            if not value <= limit:
                return f'{name} {value:.3g} above {limit:.3g}'
        return None


class IndirectSolver:
    """Solves ``problem`` from any initial state: multiple shooting, cold- or warm-started."""

    def __init__(self, *, problem: Problem, config: ShootingConfig | None = None,
                 criteria: AcceptanceCriteria | None = None, direct_intervals: int = 60) -> None:
        self.problem = problem
        self.shooting = MultipleShooting(problem=problem, config=config)
        self.criteria = criteria or AcceptanceCriteria()
        self.direct_intervals = direct_intervals

    def cold_guess(self, initial_state: np.ndarray) -> ShootingGuess | None:
        """Guess from a direct collocation solve: its states, and costates from its multipliers."""
        from lander_guidance.optimal.direct import solve_direct  # CasADi only where a cold start is needed

        direct = solve_direct(problem=self.problem, initial_state=np.asarray(initial_state, dtype=float),
                              intervals=self.direct_intervals)
        if not direct.success:
            return None
        segments = self.shooting.config.segments
        node_times = np.arange(segments) * (direct.final_time / segments)
        columns = np.hstack((direct.states, direct.costates))
        nodes = np.column_stack([np.interp(node_times, direct.times, columns[:, j])
                                 for j in range(columns.shape[1])])
        return ShootingGuess(final_time=float(direct.final_time), nodes=nodes)

    def warm_guess(self, previous: OptimalSolution, initial_state: np.ndarray) -> ShootingGuess:
        """Guess from a neighbouring solution: its nodes, with the state shift fading to zero at t_f."""
        n = previous.initial_state.shape[0]
        shift = np.asarray(initial_state, dtype=float) - previous.initial_state
        segments = previous.nodes.shape[0]
        fade = 1.0 - np.arange(segments) / segments
        nodes = previous.nodes.copy()
        nodes[:, :n] += fade[:, None] * shift
        return ShootingGuess(final_time=previous.final_time, nodes=nodes)

    def solve(self, *, initial_state: np.ndarray, previous: OptimalSolution | None = None) -> OptimalSolution:
        """Warm start from ``previous`` when given, falling back to a cold start; the result is checked."""
        x0 = np.asarray(initial_state, dtype=float)
        solution = None
        if previous is not None:
            solution = self.shooting.solve(initial_state=x0, guess=self.warm_guess(previous, x0))
            if self.criteria.rejects(solution) is None:
                return solution
        guess = self.cold_guess(x0)
        if guess is None:
            if solution is not None:
                return solution
            return OptimalSolution(problem=self.problem.name, converged=False,
                                   message='direct transcription failed', initial_state=x0,
                                   final_time=float('nan'), nodes=np.full((1, 2 * x0.shape[0]), np.nan),
                                   iterations=0)
        solution = self.shooting.solve(initial_state=x0, guess=guess)
        reason = self.criteria.rejects(solution)
        if reason is not None and solution.converged:
            solution.converged = False
            solution.message = f'rejected: {reason}'
        return solution
