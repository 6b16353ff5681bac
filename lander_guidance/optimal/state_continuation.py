"""Continuation in the initial state: from a solved extremal to the requested state, the way a walk gets there.

TVR-MOC from an arbitrary state of A is hard to shoot cold: its optimum changes structure with the lateral
offset. From a vertical descent (x = vx = θ = ω = 0, the states its walks start from) it coasts and then
burns (``lower-upper``); a few metres to the side the coast becomes a singular arc of low thrust that tilts
the vehicle (``upper-singular-upper``). Along the straight path x(s) = (1 - s) x_a + s x_b, s ∈ [0, 1], from
the vertical descent x_a with the requested state's altitude, speed and mass to the requested state x_b, each
step is solved warm from the last one:

1. the bang-bang multiple shooting, from its tangent prediction (``IndirectSolver.solve(previous=...)``);
2. the arc shooting over the last extremal's structure (a bang-bang one read off its switching function),
   from the secant through the last two solutions of that structure, on a coarse grid;
3. the structures that can be born from it (``singular.structure_births``): a burn or coast at t = 0, or a
   bang arc that turns singular, each started at the last solution, with its minimum-principle violations
   mended (``ArcShooting.repaired``).

A step that fails is halved; one that passes doubles. The last extremal is shot once more on the fine grid
and checked by the solver's acceptance criteria. Times are wall seconds; s is dimensionless.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from lander_guidance.optimal.singular import (ArcShooting, SingularArcGuess, SingularArcSettings,
                                              bang_bang_arcs, structure_births)
from lander_guidance.optimal.solution import OptimalSolution


@dataclass(frozen=True, kw_only=True)
class StateContinuationSettings:
    """Steps in s, the wall-time budget [s] and the coarse arc grid (RK4 steps per model time unit)."""

    first_step: float = 1.0
    smallest_step: float = 1e-4
    growth: float = 2.0
    time_budget_s: float = 240.0
    coarse_steps_per_unit: int = 500
    coarse_tolerance_factor: float = 100.0  # the acceptance limits of a coarse step, in multiples of the solver's
    fit_evaluations_per_unknown: int = 20  # of the Levenberg-Marquardt start on the last structure (a close guess);
    # a structure just born, or mended, keeps the shooting's own default
    repairs_per_structure: int = 2
    neighbours: int = 1  # archived extremals to continue from when the path from the walk start stops


@dataclass(kw_only=True)
class StateContinuationResult:
    """The accepted extremal at the requested state (None if the path stopped), how far s got, the steps
    taken and shots fired, and the structure after each accepted step as (s, structure)."""

    solution: OptimalSolution | None
    reached: float
    steps: int = 0
    shots: int = 0
    seconds: float = 0.0
    structures: list[tuple[float, tuple[str, ...]]] = field(default_factory=list)
    message: str = ''
    last_failures: list[str] = field(default_factory=list)  # why each shot of the last failed step failed


def walk_start_of(*, problem, state: np.ndarray) -> np.ndarray:
    """The nearest state a walk of ``problem`` may start from: ``state`` clipped to its walk-start box (SI)."""
    lower, upper = problem.walk_start_area
    return np.clip(np.asarray(state, dtype=float), lower, upper)


def nearest_extremals(*, problem, archive: list[OptimalSolution], state: np.ndarray,
                      count: int) -> list[OptimalSolution]:
    """The ``count`` extremals of ``archive`` whose initial states lie nearest ``state`` [SI], in the widths
    of the problem's initial area A (each state's range counts as 1)."""
    if count <= 0 or not archive:
        return []
    model = problem.model
    widths = np.asarray(model.initial_area_upper, dtype=float) - np.asarray(model.initial_area_lower, dtype=float)
    distances = [float(np.linalg.norm((np.asarray(extremal.initial_state) - state) / widths))
                 for extremal in archive]
    return [archive[k] for k in np.argsort(distances, kind='stable')[:count]]


def _unknowns(solver, solution: OptimalSolution) -> tuple[tuple[str, ...], np.ndarray]:
    """(structure, λ(0) and arc durations in model units) of an extremal; a bang-bang one read off σ."""
    model = solver.problem.model
    n = model.n_state
    if solution.arcs:
        durations = np.array([arc.end_s - arc.start_s for arc in solution.arcs]) / model.time_scale_s
        return tuple(arc.mode for arc in solution.arcs), np.concatenate((solution.nodes[0, n:], durations))
    times, rows, _ = solver.dense_trajectory(solution)
    structure, durations = bang_bang_arcs(model=model, times_s=times, rows=rows)
    return structure, np.concatenate((solution.nodes[0, n:], durations))


def continue_in_state(*, solver, target_state: np.ndarray, start: OptimalSolution | None = None,
                      settings: StateContinuationSettings | None = None) -> StateContinuationResult:
    """Solve ``solver.problem`` (α = 1, a model with a singular-arc law) from ``target_state`` [SI] by
    continuation from ``start`` (default: the extremal from ``walk_start_of(target_state)``, solved cold)."""
    settings = settings or StateContinuationSettings()
    began = time.perf_counter()
    problem = solver.problem
    model = problem.model
    n = model.n_state
    criteria = solver.criteria
    factor = settings.coarse_tolerance_factor
    loose = replace(criteria, **{name: getattr(criteria, name) * factor for name in (
        'final_state_error', 'state_defect', 'relative_costate_defect', 'hamiltonian', 'transversality')})
    x_b = np.asarray(target_state, dtype=float)
    if start is None:
        x_a = walk_start_of(problem=problem, state=x_b)
        start = solver.solve(initial_state=x_a, homotopy=False)
        if criteria.rejects(start) is not None:
            start = solver.solve(initial_state=x_a)
    result = StateContinuationResult(solution=None, reached=0.0)
    if criteria.rejects(start) is not None:
        result.message = f'no extremal at the start: {start.message}'
        return result
    x_a = np.asarray(start.initial_state, dtype=float)
    fine = SingularArcSettings()
    coarse_new = replace(fine, steps_per_unit=settings.coarse_steps_per_unit,
                         singular_tolerance=fine.singular_tolerance * 10.0 * factor,
                         sign_tolerance=fine.sign_tolerance * factor)
    coarse = replace(coarse_new, fit_evaluations_per_unknown=settings.fit_evaluations_per_unknown)

    def shoot(structure, z, state, arc_settings):
        if np.any(z[n:] <= 0.0) or not np.all(np.isfinite(z)):
            return None, None
        shooting = ArcShooting(problem=problem, structure=structure, settings=arc_settings)
        result.shots += 1
        return shooting, shooting.solve(initial_state=state,
                                        guess=SingularArcGuess(costate=z[:n], durations=z[n:]))

    current, s, step = start, 0.0, settings.first_step
    history: list[tuple[float, tuple[str, ...], np.ndarray]] = []
    while s < 1.0:
        if time.perf_counter() - began > settings.time_budget_s:
            result.message = f'time budget of {settings.time_budget_s:g} s spent at s = {s:.4g}'
            break
        if step < settings.smallest_step:
            result.message = f'step below {settings.smallest_step:g} at s = {s:.4g}'
            break
        s_next = min(1.0, s + step)
        state = x_a + s_next * (x_b - x_a)
        result.steps += 1
        accepted = None
        result.last_failures = []
        if not current.arcs:
            warm = solver.solve(initial_state=state, previous=current, fallback=False, homotopy=False)
            result.shots += 1
            if criteria.rejects(warm) is None:
                accepted = warm
            else:
                result.last_failures.append(f'bang-bang warm: {warm.message}')
        if accepted is None:
            structure, z = _unknowns(solver, current)
            same = [(s_k, z_k) for s_k, st_k, z_k in history[-2:] if st_k == structure]
            if len(same) == 2:
                (s1, z1), (s2, z2) = same
                z = z2 + (z2 - z1) * (s_next - s2) / (s2 - s1)
            queue = [(structure, z)] + structure_births(structure=structure, unknowns=z, n_state=n)
            for candidate, guess in queue:
                shooting, trial = shoot(candidate, guess, state, coarse if candidate == structure else coarse_new)
                if trial is None:
                    continue
                if loose.rejects(trial) is None:
                    accepted = trial
                    break
                result.last_failures.append(f'{candidate}: {loose.rejects(trial)}')
                if trial.arcs:  # shot, but against the minimum principle: mend it
                    for mended, mended_guess in shooting.repaired(trial)[:settings.repairs_per_structure]:
                        _, again = shoot(mended, np.concatenate((mended_guess.costate, mended_guess.durations)),
                                         state, coarse_new)
                        if again is not None and loose.rejects(again) is None:
                            accepted = again
                            break
                    if accepted is not None:
                        break
        if accepted is None:
            step /= 2.0
            continue
        current, s = accepted, s_next
        structure, z = _unknowns(solver, current)
        history.append((s, structure, z))
        result.structures.append((s, structure))
        step *= settings.growth
    result.reached = s
    result.seconds = time.perf_counter() - began
    if s < 1.0:
        return result
    if current.arcs:  # the coarse extremal, shot again on the fine grid
        structure, z = _unknowns(solver, current)
        _, polished = shoot(structure, z, x_b, fine)
        if polished is None or criteria.rejects(polished) is not None:
            result.message = f'the fine grid rejects the extremal: {polished.message if polished else "no guess"}'
            result.seconds = time.perf_counter() - began
            return result
        current = polished
    result.solution = current
    result.message = 'converged'
    result.seconds = time.perf_counter() - began
    return result
