"""How good are the indirect solutions of a problem: solved share, Pontryagin residuals, and agreement
with an independent direct transcription.

Initial states are drawn uniformly in A, or, for a problem whose random walks start from a narrower
area (TVR: a vertical descent), reached as the paper reaches them: by random walks from those starts,
every solve of a walk (its cold start and each warm step) counting as one attempt.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from lander_guidance.data.walks import WalkSettings, random_walk
from lander_guidance.optimal.solution import OptimalSolution
from lander_guidance.optimal.solve import IndirectSolver
from lander_guidance.optimal.verify import reference_check
from lander_sim.problems import Problem


def _starts_are_area(problem: Problem) -> bool:
    lower, upper = problem.walk_start_area
    return bool(np.array_equal(lower, problem.model.initial_area_lower)
                and np.array_equal(upper, problem.model.initial_area_upper))


STATE_SOURCES = ('auto', 'uniform', 'walks')


def attempt_solves(*, solver: IndirectSolver, n: int, rng: np.random.Generator,
                   walk_length: int = 20, states: str = 'auto') -> tuple[list[OptimalSolution], int]:
    """``n`` solve attempts: (accepted solutions, rejected count). ``states``: 'uniform' in A, 'walks' from
    the problem's walk starts, or 'auto' (uniform where the walks start anywhere in A, else walks)."""
    problem = solver.problem
    if states not in STATE_SOURCES:
        raise ValueError(f'states {states!r}: one of {", ".join(STATE_SOURCES)}')
    if states == 'uniform' or (states == 'auto' and _starts_are_area(problem)):
        model = problem.model
        solutions = [solver.solve(initial_state=x0) for x0 in
                     rng.uniform(model.initial_area_lower, model.initial_area_upper, size=(n, model.n_state))]
        accepted = [s for s in solutions if solver.criteria.rejects(s) is None]
        return accepted, n - len(accepted)
    accepted, rejected = [], 0
    while len(accepted) + rejected < n:
        left = n - len(accepted) - rejected
        settings = WalkSettings(max_length=min(walk_length, left), start_attempts=min(10, left))
        walk = random_walk(solver=solver, rng=rng, settings=settings)
        accepted += walk.trajectories
        rejected += walk.rejected
    return accepted, rejected


@dataclass(kw_only=True)
class DirectAgreement:
    """Indirect against direct cost on the same initial states (relative gaps, (indirect - direct) / direct)."""

    gaps: list[float]
    direct_failures: int
    guided_better: int = 0  # states where IPOPT from the cold guess stopped at a worse local optimum

    @property
    def max_abs_gap(self) -> float:
        return max((abs(g) for g in self.gaps), default=float('nan'))


def direct_agreement(*, problem: Problem, solutions: list[OptimalSolution], intervals: int = 150) -> DirectAgreement:
    """Solve each initial state again by Hermite-Simpson collocation (IPOPT) and compare costs.

    The direct cost is the better of two IPOPT runs: from the cold guess (straight line, hover thrust,
    the first t_f that succeeds among 1, 2 and 3 times the indirect one) and from the indirect
    trajectory itself. A mass-optimal landing has local optima with other switching structures, and the
    cold run alone may stop at one of them (``guided_better`` counts those states); a direct optimum
    better than the indirect extremal shows as a positive gap either way. A time-optimal problem (QUAD-TOC,
    α = 1) compares t_f.
    """
    from lander_guidance.optimal.direct import solve_direct, solve_direct_tries

    gaps, failures, guided_better = [], 0, 0
    for solution in solutions:
        guesses = tuple(factor * solution.final_time for factor in (1.0, 2.0, 3.0))
        cold = solve_direct_tries(final_time_guesses=guesses, problem=problem,
                                  initial_state=solution.initial_state, intervals=intervals)
        guided = solve_direct(problem=problem, initial_state=solution.initial_state, intervals=intervals,
                              trajectory_guess=(solution.times, solution.states, solution.controls,
                                                solution.final_time))
        runs = [run for run in (cold, guided) if run.success]
        if not runs:
            failures += 1
            continue
        direct = min(runs, key=lambda run: run.cost)
        if direct is guided and (not cold.success or guided.cost < cold.cost * (1.0 - 1e-4)):
            guided_better += 1
        gaps.append((solution.cost - direct.cost) / direct.cost)
    return DirectAgreement(gaps=gaps, direct_failures=failures, guided_better=guided_better)


def _independent_checks(*, problem: Problem, solutions: list[OptimalSolution], direct: int, reference: int,
                        prefix: str = '') -> dict:
    """The DOP853 re-integration of the first ``reference`` solutions and the direct agreement of the first
    ``direct`` ones, as report entries named with ``prefix``."""
    checks = [reference_check(problem=problem, solution=s) for s in solutions[:reference]]
    report = {
        f'{prefix}reference_max_final_state_error': max((c.final_state_error for c in checks), default=None),
        f'{prefix}reference_max_abs_hamiltonian': max((c.max_abs_hamiltonian for c in checks), default=None),
    }
    if direct:
        agreement = direct_agreement(problem=problem, solutions=solutions[:direct])
        report.update({f'{prefix}direct_relative_cost_gaps': agreement.gaps,
                       f'{prefix}direct_max_abs_gap': agreement.max_abs_gap,
                       f'{prefix}direct_failures': agreement.direct_failures,
                       f'{prefix}direct_cold_local_optima': agreement.guided_better})
    return report


def solver_quality(*, problem: Problem, n: int = 200, direct: int = 10, seed: int = 2018,
                   reference: int = 10, states: str = 'auto') -> dict:
    """Figures of merit of ``n`` solve attempts of ``problem`` (JSON-ready), from the initial ``states`` of
    ``attempt_solves``. Extremals shot over arc structures (singular arcs) are counted and checked the same two
    ways on their own (``arcs_`` entries)."""
    solver = IndirectSolver(problem=problem)
    rng = np.random.default_rng(seed)
    started = time.perf_counter()
    accepted, rejected = attempt_solves(solver=solver, n=n, rng=rng, states=states)
    elapsed = time.perf_counter() - started
    report = {
        'problem': problem.name, 'alpha': problem.alpha, 'states': states, 'attempts': n, 'accepted': len(accepted),
        'rejected': rejected, 'solved_share': len(accepted) / n, 'seconds_per_attempt': elapsed / n,
        'max_final_state_error': max((s.final_state_error for s in accepted), default=None),
        'max_state_defect': max((s.max_state_defect for s in accepted), default=None),
        'max_abs_hamiltonian': max((s.max_abs_hamiltonian for s in accepted), default=None),
        'max_transversality_error': max((s.transversality_error for s in accepted), default=None),
        'final_time_range_s': ([min(s.final_time for s in accepted), max(s.final_time for s in accepted)]
                               if accepted else None),
        'units': 'errors in model units (LandingModel); times in s',
        **_independent_checks(problem=problem, solutions=accepted, direct=direct, reference=reference),
    }
    with_arcs = [s for s in accepted if s.arcs]
    if with_arcs:
        report['accepted_with_arcs'] = len(with_arcs)
        report['arc_structures'] = sorted({'-'.join(arc.mode for arc in s.arcs) for s in with_arcs})
        report.update(_independent_checks(problem=problem, solutions=with_arcs, direct=direct, reference=reference,
                                          prefix='arcs_'))
    if problem.note:
        report['note'] = problem.note
    return report
