"""One-call indirect solves: warm start, cold start (direct transcription -> costate guess -> shooting),
and, for α > 0, continuation from the quadratic extremal (``homotopy``)."""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from lander_guidance.optimal.homotopy import HomotopySettings, continue_to
from lander_guidance.optimal.shooting import MultipleShooting, ShootingConfig, ShootingGuess
from lander_guidance.optimal.solution import OptimalSolution
from lander_sim.problems import Problem

if TYPE_CHECKING:
    from lander_guidance.optimal.state_continuation import StateContinuationSettings


@dataclass(frozen=True, kw_only=True)
class AcceptanceCriteria:
    """What a solution must satisfy before it is used or stored (model units, ``LandingModel``)."""

    final_state_error: float = 1e-6
    state_defect: float = 1e-6
    relative_costate_defect: float = 1e-6
    hamiltonian: float = 1e-6
    transversality: float = 1e-6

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
            ('|lambda(t_f)| of a free state', solution.transversality_error, self.transversality),
        )
        for name, value, limit in checks:
            if not value <= limit:
                return f'{name} {value:.3g} above {limit:.3g}'
        return None


# where the arcs of a direct solution fail, the arcs from a state this fraction of A's range away, then back
TIME_OPTIMAL_NUDGE = 1e-3
# Newton steps of a warm time-optimal step's quick attempt at each structure (a walk step converges in 2-4), and
# the structures it tries (each failure costs ~0.1-0.3 s; the Levenberg-Marquardt fallback ~4 s)
WARM_NEWTON_STEPS = 8
WARM_STRUCTURE_ATTEMPTS = 12


def regularised_problem(*, problem: Problem) -> Problem:
    """The problem at its ``regularised_alpha`` (QUAD-TOC: α = 1 − 1e-3, smooth u2 and no singular arcs), solved
    as any problem with α < 1."""
    if problem.regularised_alpha is None:
        raise ValueError(f'{problem.name} has no regularised alpha')
    return replace(problem, alpha=problem.regularised_alpha, regularised_alpha=None)


class IndirectSolver:
    """Solves ``problem`` from any initial state: multiple shooting, cold- or warm-started.

    Order of attempts: warm (from ``previous``), then cold at the problem's α, then (α > 0) the
    quadratic problem cold and the homotopy in α from its extremal, then (α = 1, a model with a
    singular-arc law, ``arc_structures``) single shooting over the arc structures that a finer direct
    solution shows (``singular``: a bang-bang control with singular arcs), and last, for a problem whose walks
    start in a smaller box than A (TVR), the continuation in the initial state from the nearest start of a walk
    (``state_continuation``). ``last_path`` names the one that produced the latest solution.

    A problem with a ``regularised_alpha`` (QUAD-TOC: two bang-bang controls, one with singular arcs, which the
    multiple shooting cannot represent) is solved over arcs only (``solve_time_optimal``).
    """

    def __init__(self, *, problem: Problem, config: ShootingConfig | None = None,
                 criteria: AcceptanceCriteria | None = None, direct_intervals: int = 60,
                 homotopy: HomotopySettings | None = None, arc_structures: bool = True,
                 arc_direct_intervals: int = 300, arc_attempts: int = 8,
                 state_continuation: 'StateContinuationSettings | None' = None, archive_size: int = 64,
                 warm_neighbours: bool = True) -> None:
        self.problem = problem
        self.config = config or ShootingConfig(segments=problem.shooting_segments,
                                                 steps_per_segment=problem.shooting_steps_per_segment,
                                                 integrator=problem.shooting_integrator)
        self.shooting = MultipleShooting(problem=problem, config=self.config)
        self.criteria = criteria or AcceptanceCriteria()
        self.direct_intervals = direct_intervals
        self.homotopy = homotopy or HomotopySettings()
        self.arc_structures = (arc_structures and problem.alpha == 1.0
                               and problem.model.singular_arc is not None)
        self.arc_direct_intervals = arc_direct_intervals
        self.arc_attempts = arc_attempts
        # from a state outside the box its walks start from: the continuation from the nearest state inside it
        walk_lower, walk_upper = problem.walk_start_area
        narrower = (np.any(walk_lower != np.asarray(problem.model.initial_area_lower))
                    or np.any(walk_upper != np.asarray(problem.model.initial_area_upper)))
        self.state_continuation = self.arc_structures and bool(narrower)
        self.state_continuation_settings = state_continuation
        self.extremal_archive: list[OptimalSolution] = []  # extremals found by the state continuation
        self.last_state_continuation = None
        self.archive_size = archive_size
        self.last_path = ''
        self.last_homotopy = None
        # a 'regularised' stand-in (``solve_time_optimal``): whether it passed the criteria as the extremal of its α
        self.last_stand_in_accepted = False
        # a time-optimal warm step: Newton over the neighbour's structure and those one short arc away first
        # (``warm_time_optimal``); False: the Levenberg-Marquardt start over its variants alone, as before
        self.warm_neighbours = warm_neighbours

    def cold_guess(self, initial_state: np.ndarray, *, alpha: float | None = None,
                   intervals: int | None = None) -> ShootingGuess | None:
        """Guess (model units) from a direct collocation solve: its states, and costates from its
        multipliers."""
        direct = self._direct_solution(initial_state, intervals=intervals or self.direct_intervals, alpha=alpha)
        if not direct.success:
            return None
        model = self.problem.model
        segments = self.shooting.config.segments
        node_times = np.arange(segments) * (direct.final_time / segments)
        columns = np.hstack((model.to_model_units(direct.states), direct.costates))
        nodes = np.column_stack([np.interp(node_times, direct.times, columns[:, j])
                                 for j in range(columns.shape[1])])
        return ShootingGuess(final_time=float(direct.final_time) / model.time_scale_s, nodes=nodes)

    def _direct_solution(self, initial_state: np.ndarray, *, intervals: int, alpha: float | None = None):
        """The direct collocation solve from the SI ``initial_state`` on ``intervals`` intervals, tried from
        the default final-time guess and then from multiples of the typical one (``direct.solve_direct_tries``)."""
        # CasADi only where a direct solve is needed
        from lander_guidance.optimal.direct import default_final_time, solve_direct_tries

        x0 = np.asarray(initial_state, dtype=float)
        typical = default_final_time(problem=self.problem, initial_state=x0)
        return solve_direct_tries(final_time_guesses=(None, 2.0 * typical, 3.0 * typical, 0.6 * typical),
                                  problem=self.problem, initial_state=x0, intervals=intervals, alpha=alpha)

    def warm_guess(self, previous: OptimalSolution, initial_state: np.ndarray) -> ShootingGuess:
        """Guess from a neighbouring solution and its last Newton Jacobian: the tangent prediction
        (``MultipleShooting.tangent_guess``), else its nodes with the state shift fading to zero at t_f."""
        predicted = self.shooting.tangent_guess(previous=previous, initial_state=initial_state)
        return predicted if predicted is not None else self.shifted_guess(previous, initial_state)

    def shifted_guess(self, previous: OptimalSolution, initial_state: np.ndarray) -> ShootingGuess:
        """Guess from a neighbouring solution: its nodes with the state shift fading to zero at t_f, and its
        last Newton Jacobian."""
        model = self.problem.model
        n = model.n_state
        shift = model.to_model_units(initial_state) - model.to_model_units(previous.initial_state)
        segments = previous.nodes.shape[0]
        fade = 1.0 - np.arange(segments) / segments
        nodes = previous.nodes.copy()
        nodes[:, :n] += fade[:, None] * shift
        return ShootingGuess(final_time=previous.final_time / model.time_scale_s, nodes=nodes,
                             jacobian=previous.jacobian)

    def _checked(self, solution: OptimalSolution, path: str) -> OptimalSolution:
        reason = self.criteria.rejects(solution)
        if reason is not None and solution.converged:
            solution.converged = False
            solution.message = f'rejected: {reason}'
        self.last_path = path
        return solution

    def solve_by_homotopy(self, initial_state: np.ndarray) -> OptimalSolution | None:
        """Quadratic problem (α = 0) cold, then continuation in α to the problem's α."""
        x0 = np.asarray(initial_state, dtype=float)
        guess = self.cold_guess(x0, alpha=0.0)
        if guess is None:
            return None
        quadratic = MultipleShooting(problem=self.problem, config=self.config, alpha=0.0)
        start = quadratic.solve(initial_state=x0, guess=guess)
        if not start.converged:
            return start
        result = continue_to(problem=self.problem, start=start, config=self.config, settings=self.homotopy)
        self.last_homotopy = result
        if result.solution is None:
            failed = start
            failed.converged = False
            failed.message = f'homotopy: {result.message}'
            return failed
        return result.solution

    def solve_by_arcs(self, initial_state: np.ndarray) -> OptimalSolution | None:
        """A direct solution on ``arc_direct_intervals`` intervals, then single shooting over each arc structure
        read off it (``singular.guesses_from_direct``) until one passes; a structure that is shot but breaks the
        minimum principle is mended first (``ArcShooting.repaired``); at most ``arc_attempts`` structures. None
        when the direct solve fails or shows no structure to shoot."""
        from lander_guidance.optimal.singular import guesses_from_direct

        x0 = np.asarray(initial_state, dtype=float)
        direct = self._direct_solution(x0, intervals=self.arc_direct_intervals)
        if not direct.success:
            return None
        return self._shoot_structures(x0, guesses_from_direct(problem=self.problem, times_s=direct.times,
                                                              controls=direct.controls, costates=direct.costates))

    def warm_arcs(self, previous: OptimalSolution, initial_state: np.ndarray) -> OptimalSolution | None:
        """From a neighbouring extremal with arcs: its λ0 and arc durations as the guess, its structure first,
        then simpler ones (``singular.structure_variants``: where an arc vanishes between the two states),
        each mended where it breaks the minimum principle, as in ``solve_by_arcs``. A variant that starts on a
        singular arc (whatever its secondary mode), which the arc shooting refuses, is left out; None where none
        is left (the tail of a plan cut inside a singular arc)."""
        from lander_guidance.optimal.singular import SINGULAR, SingularArcGuess, split_mode, structure_variants

        model = self.problem.model
        costate = np.asarray(previous.nodes[0, model.n_state:], dtype=float)
        arcs = [(arc.mode, (arc.end_s - arc.start_s) / model.time_scale_s) for arc in previous.arcs]
        final_time = previous.final_time / model.time_scale_s
        queue = [(tuple(mode for mode, _ in variant),
                  SingularArcGuess(costate=costate, durations=np.array([d for _, d in variant])))
                 for variant in structure_variants(arcs, final_time=final_time)
                 if split_mode(variant[0][0])[0] != SINGULAR]  # 'singular/upper' starts singular too
        return self._shoot_structures(np.asarray(initial_state, dtype=float), queue)

    def warm_time_optimal(self, previous: OptimalSolution, initial_state: np.ndarray) -> OptimalSolution | None:
        """A warm step of a time-optimal walk from the neighbouring extremal ``previous`` (with arcs): Newton
        alone from its λ0 and arc durations (no Levenberg-Marquardt start, at most ``WARM_NEWTON_STEPS`` steps)
        over its structure and the structures one short arc away (``warm_arcs.neighbour_structures``: a short arc
        at its other bound, or gone), each mended where it breaks the minimum principle; where none passes,
        ``warm_arcs`` (the Levenberg-Marquardt start over its variants). The same acceptance as every solve."""
        from lander_guidance.optimal.singular import SingularArcGuess
        from lander_guidance.optimal.warm_arcs import neighbour_structures

        model = self.problem.model
        x0 = np.asarray(initial_state, dtype=float)
        costate = np.asarray(previous.nodes[0, model.n_state:], dtype=float)
        arcs = [(arc.mode, (arc.end_s - arc.start_s) / model.time_scale_s) for arc in previous.arcs]
        variants = neighbour_structures(arcs, final_time=previous.final_time / model.time_scale_s)
        queue = [(tuple(mode for mode, _ in variant),
                  SingularArcGuess(costate=costate, durations=np.array([d for _, d in variant]),
                                   jacobian=previous.arc_jacobian if k == 0 else None))  # its own structure's
                 for k, variant in enumerate(variants)]
        shot = self._shoot_structures(x0, queue, fit=False, max_iterations=WARM_NEWTON_STEPS,
                                      attempts=WARM_STRUCTURE_ATTEMPTS)
        if shot is not None and self.criteria.rejects(shot) is None:
            return shot
        return self.warm_arcs(previous, x0)

    def _shoot_structures(self, x0: np.ndarray, queue: list, *, fit: bool = True, max_iterations: int | None = None,
                          attempts: int | None = None) -> OptimalSolution | None:
        """Shoot each (structure, guess) of ``queue`` in turn until one passes, mending violations first
        (``fit``, ``max_iterations``: ``ArcShooting.solve``'s; at most ``attempts`` structures, default
        ``arc_attempts``)."""
        from lander_guidance.optimal.singular import ArcShooting

        tried, last = set(), None
        while queue and len(tried) < (attempts or self.arc_attempts):
            structure, guess = queue.pop(0)
            if structure in tried:
                continue
            tried.add(structure)
            shooting = ArcShooting(problem=self.problem, structure=structure)
            last = shooting.solve(initial_state=x0, guess=guess, fit=fit, max_iterations=max_iterations)
            if self.criteria.rejects(last) is None:
                break
            if last.arcs:  # shot, but against the minimum principle somewhere: mend that stretch next
                queue = shooting.repaired(last) + queue
        return last

    def solve_by_state_continuation(self, initial_state: np.ndarray) -> OptimalSolution | None:
        """The continuation in the initial state (``state_continuation``) from the walk start nearest
        ``initial_state``, and when that path stops, from the nearest extremals this solver has found by it
        before (``extremal_archive``; at most ``neighbours`` of them, each within the time budget). An accepted
        extremal joins the archive (the oldest leaves it beyond ``archive_size``). None when every path stops;
        ``last_state_continuation`` holds the last path's ``StateContinuationResult`` and where it started."""
        from lander_guidance.optimal.state_continuation import (StateContinuationSettings, continue_in_state,
                                                                nearest_extremals)

        settings = self.state_continuation_settings or StateContinuationSettings()
        x0 = np.asarray(initial_state, dtype=float)
        starts = [None] + nearest_extremals(problem=self.problem, archive=self.extremal_archive, state=x0,
                                            count=settings.neighbours)
        for start in starts:
            result = continue_in_state(solver=self, target_state=x0, start=start, settings=settings)
            self.last_state_continuation = (result, 'walk start' if start is None else 'stored extremal')
            if result.solution is not None and self.criteria.rejects(result.solution) is None:
                self.extremal_archive.append(result.solution)
                del self.extremal_archive[:-self.archive_size]
                return result.solution
        return None

    def _inside_walk_start(self, x0: np.ndarray) -> bool:
        lower, upper = self.problem.walk_start_area
        return bool(np.all(x0 >= np.asarray(lower)) and np.all(x0 <= np.asarray(upper)))

    def dense_trajectory(self, solution: OptimalSolution) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Times [s], rows of (x [SI], λ) and ∫_0^t L dt of an accepted extremal, on a fine grid, whichever
        path solved it (``MultipleShooting.dense_trajectory``, ``ArcShooting.dense_trajectory``)."""
        if solution.arcs:
            from lander_guidance.optimal.singular import ArcShooting

            return ArcShooting.for_solution(problem=self.problem, solution=solution).dense_trajectory(solution)
        return self.shooting.dense_trajectory(solution)

    def dense_controls(self, solution: OptimalSolution, dense: tuple) -> np.ndarray:
        """The control along ``dense`` = ``dense_trajectory(solution)``: u*(x, λ) of the multiple shooting, or
        each arc's own control for an extremal with arcs (``ArcShooting.dense_controls``: a singular arc's
        control is its law's, not the bang-bang u*)."""
        times, rows, _ = dense
        if solution.arcs:
            from lander_guidance.optimal.singular import ArcShooting

            return ArcShooting.for_solution(problem=self.problem, solution=solution).dense_controls(
                solution, times, rows)
        return self.shooting.dense_controls(rows)

    def solve_time_optimal(self, *, initial_state: np.ndarray, previous: OptimalSolution | None = None,
                           fallback: bool = True) -> OptimalSolution:
        """A problem with a ``regularised_alpha``: over the arcs of ``previous`` when given (``warm_arcs``),
        else (or, unless ``fallback`` is False, where that fails) over the arc structures of a direct solution
        (``solve_by_arcs``); where those fail, the same from a state ``TIME_OPTIMAL_NUDGE`` × A's range away and
        warm from there back (a state of mirror symmetry, x = vx = θ = 0 for QUAD, has a symmetric direct
        solution whose singular arc from t = 0 breaks Kelley's condition, between two mirrored optima); and
        where all fail the extremal of the regularised problem (the whole chain of ``solve`` at
        ``regularised_alpha``), returned with ``converged`` False and a message that says so
        (``last_stand_in_accepted``: whether it passed the criteria as that problem's extremal)."""
        x0 = np.asarray(initial_state, dtype=float)
        shot = None
        if previous is not None and previous.arcs:
            shot = self.warm_time_optimal(previous, x0) if self.warm_neighbours else self.warm_arcs(previous, x0)
            if shot is not None and (self.criteria.rejects(shot) is None or not fallback):
                return self._checked(shot, 'warm')
            if not fallback:  # every variant of its structure starts on a singular arc
                self.last_path = 'warm'
                return self._failed(x0, 'no arc structure of the neighbour that starts with a bang arc')
        arcs = self.solve_by_arcs(x0)
        shot = arcs if arcs is not None else shot
        if shot is not None and self.criteria.rejects(shot) is None:
            return self._checked(shot, 'arcs')
        model = self.problem.model
        nudged = self.solve_by_arcs(x0 + TIME_OPTIMAL_NUDGE * (np.asarray(model.initial_area_upper)
                                                                - np.asarray(model.initial_area_lower)))
        if nudged is not None and self.criteria.rejects(nudged) is None:
            back = self.warm_arcs(nudged, x0)
            if back is not None and self.criteria.rejects(back) is None:
                return self._checked(back, 'arcs from a nudged state')
            shot = back if back is not None else shot
        reason = ('no arc structure read off a direct solution' if shot is None
                  else self.criteria.rejects(shot))
        regularised = IndirectSolver(problem=regularised_problem(problem=self.problem), config=self.config,
                                     criteria=self.criteria, direct_intervals=self.direct_intervals,
                                     homotopy=self.homotopy)
        stand_in = regularised.solve(initial_state=x0)
        self.last_stand_in_accepted = bool(stand_in.converged)  # checked by ``regularised`` at its own α
        stand_in.message = (f'time-optimal arcs failed ({reason}); regularised extremal '
                            f'(alpha = {self.problem.regularised_alpha:g}, {stand_in.message}), not the solution')
        stand_in.converged = False
        self.last_path = 'regularised'
        return stand_in

    def solve(self, *, initial_state: np.ndarray, previous: OptimalSolution | None = None,
              fallback: bool = True, homotopy: bool = True) -> OptimalSolution:
        """Warm start from ``previous`` when given (over its arcs first, when it has them), falling back
        (unless ``fallback`` is False) to a cold start and then (unless ``homotopy`` is False) the
        continuation in α and the arc structures; the result is checked. A problem with a
        ``regularised_alpha`` goes to ``solve_time_optimal``."""
        x0 = np.asarray(initial_state, dtype=float)
        self.last_homotopy = None
        if self.problem.regularised_alpha is not None:
            return self.solve_time_optimal(initial_state=x0, previous=previous, fallback=fallback)
        solution = None
        if previous is not None and previous.arcs and self.arc_structures:
            solution = self.warm_arcs(previous, x0)
            if solution is not None and self.criteria.rejects(solution) is None:
                return self._checked(solution, 'warm')
        if previous is not None:
            solution = self.shooting.solve(initial_state=x0, guess=self.warm_guess(previous, x0))
            if self.criteria.rejects(solution) is None or not fallback:
                return self._checked(solution, 'warm')
        guess = self.cold_guess(x0)
        if guess is not None:
            solution = self.shooting.solve(initial_state=x0, guess=guess)
            if self.criteria.rejects(solution) is None or self.problem.alpha == 0.0:
                return self._checked(solution, 'cold')
        continued = None
        if self.problem.alpha > 0.0 and homotopy:
            continued = self.solve_by_homotopy(x0)
            if continued is not None and self.criteria.rejects(continued) is None:
                return self._checked(continued, 'homotopy')
        if self.arc_structures and homotopy:
            shot = self.solve_by_arcs(x0)
            if shot is not None and self.criteria.rejects(shot) is None:
                return self._checked(shot, 'arcs')
        if self.state_continuation and homotopy and not self._inside_walk_start(x0):
            continued_in_state = self.solve_by_state_continuation(x0)
            if continued_in_state is not None:
                return self._checked(continued_in_state, 'state continuation')
        if continued is not None:
            return self._checked(continued, 'homotopy')
        if solution is not None:
            return self._checked(solution, 'cold')
        self.last_path = 'cold'
        return self._failed(x0, 'direct transcription failed')

    def _failed(self, x0: np.ndarray, message: str) -> OptimalSolution:
        """A solution that is none: not converged, with ``message``."""
        return OptimalSolution(problem=self.problem.name, converged=False, message=message, initial_state=x0,
                               final_time=float('nan'), nodes=np.full((1, 2 * x0.shape[0]), np.nan),
                               iterations=0, alpha=self.problem.alpha)
