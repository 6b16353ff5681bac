"""Extremals whose bang-bang control has a singular arc: single shooting over a given arc structure.

Near a vertical descent the mass-optimal TVR landing burns briefly, then flies a long arc of low thrust with
the gimbal at a limit (thrust spent on torque, to tilt the vehicle before the final burn), then burns at
full thrust. On the middle arc the switching function σ vanishes identically, H is linear in the thrust, and
the bang-bang law leaves the thrust undetermined; the model's ``SingularArcLaw`` gives the value that keeps
σ̈ = 0. A bang-bang shooting cannot represent that arc, and the continuation in α folds before α = 1.

Unknowns: λ(0) and the arc durations (model units). Conditions: the fixed final states, λ_i(t_f) = 0 for
the free ones, H(t_f) = 0 (free final time), σ = σ̇ = 0 where the singular arc begins, and σ = 0 where two
bang arcs meet. A first-order singular arc may end with a jump of the control, so its exit is free. Each arc
is integrated by fixed-step RK4 whose step counts stay fixed during a solve (the residual is then smooth in
the unknowns); the Jacobian comes from central differences; Levenberg-Marquardt from the guess, then Newton
with backtracking (both on the durations' absolute values, so a step may take a short arc through zero).

An extremal is checked against the minimum principle along every arc before it counts as converged: on a
bang arc σ has the sign of its bound, on the singular arc |σ| and |σ̇| stay below a tolerance, the singular
control lies within its bounds, and Kelley's condition ∂σ̈/∂u ≤ 0 (for a minimum) holds.

A model whose law names a second bang-bang control without singular arcs (``SingularArcLaw.secondary_index``,
QUAD-TOC's thrust next to its singular pitch rate) gives each arc a mode of that control as well, written
'<mode>/<secondary mode>' (e.g. 'lower/upper': u2 at its lower bound, u1 at its upper one). Its switches are
junctions like the others, each with the condition σ_s = 0 of the control that switches there, so no RK4 step
straddles a switch and the residual stays smooth; on every arc σ_s must have the sign of its mode. An arc mode
without a secondary part leaves that control to the model's own law, as TVR-MOC's gimbal is.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import lru_cache

import numba
import numpy as np
from scipy.optimize import root

from lander_guidance.optimal.solution import OptimalSolution
from lander_sim.problems import Problem

UPPER, LOWER, SINGULAR = 'upper', 'lower', 'singular'
BROYDEN_STEPS_PER_NEWTON_STEP = 4  # the iteration cap of a solve from a neighbour's Jacobian, per Newton step
MODES = (UPPER, LOWER, SINGULAR)
BANG_SINGULAR_BANG = (UPPER, SINGULAR, UPPER)
SECONDARY_MODES = (UPPER, LOWER)


def split_mode(mode: str) -> tuple[str, str | None]:
    """(mode of the singular-arc control, mode of the secondary bang-bang control or None) of an arc mode."""
    primary, _, secondary = mode.partition('/')
    return primary, secondary or None


def _mode_codes(mode: str) -> tuple[int, int]:
    """(0/1/2 for upper/lower/singular, 0/1 for a secondary upper/lower bound or -1: the model's law)."""
    primary, secondary = split_mode(mode)
    return MODES.index(primary), -1 if secondary is None else SECONDARY_MODES.index(secondary)


@dataclass(frozen=True, kw_only=True)
class Arc:
    """One arc of an extremal: the mode of the bang-bang control on it, and its start and end [s]."""

    mode: str
    start_s: float
    end_s: float

    def as_dict(self) -> dict:
        return {'mode': self.mode, 'start_s': self.start_s, 'end_s': self.end_s}


@dataclass(frozen=True, kw_only=True)
class SingularArcGuess:
    """λ(0) (model units) and the arc durations (model time), in the order of the structure."""

    costate: np.ndarray
    durations: np.ndarray
    jacobian: np.ndarray | None = None  # the neighbour's last residual Jacobian in these unknowns (warm steps)


@dataclass(frozen=True, kw_only=True)
class Violation:
    """Where an arc breaks the minimum principle: its index, why, the modes that would obey it there, and
    the stretch of failing grid points (model time)."""

    arc: int
    message: str
    better_modes: tuple[str, ...]
    start: float
    end: float


@dataclass(frozen=True, kw_only=True)
class SingularArcSettings:
    """Discretisation, Newton and minimum-principle settings of ``ArcShooting`` (model units)."""

    steps_per_unit: int = 2000  # RK4 steps per model time unit
    tolerance: float = 1e-11  # max |residual| of a converged solve
    max_iterations: int = 30  # Newton iterations after the Levenberg-Marquardt start
    difference_step: float = 1e-7  # relative step of the central differences
    singular_tolerance: float = 1e-6  # max |σ|, |σ̇| on the singular arc
    sign_tolerance: float = 1e-9  # how far σ may cross to the wrong side of 0 on a bang arc
    samples: int = 100  # stored samples, uniform in time
    fit_evaluations_per_unknown: int = 100  # residual evaluations of the Levenberg-Marquardt start, per unknown


@lru_cache(maxsize=None)
def _arc_propagator(model):
    """Compiled RK4 along one arc: (y (2n+1: x, λ, J), duration, steps, mode 0/1/2, secondary mode -1/0/1, alpha)
    -> y at its end (``_mode_codes``)."""
    law = model.singular_arc
    rhs_at = numba.njit(model.rhs_with_control)
    control_law = numba.njit(model.optimal_control)
    singular_control = numba.njit(law.control)
    cost_rate = numba.njit(model.running_cost)
    index = law.control_index
    upper, lower = model.control_upper[index], model.control_lower[index]
    second = -1 if law.secondary_index is None else law.secondary_index
    second_upper = model.control_upper[second] if second >= 0 else 0.0
    second_lower = model.control_lower[second] if second >= 0 else 0.0
    dim = 2 * model.n_state
    n_control = model.n_control

    @numba.njit
    def arc_control(y, mode, secondary, alpha, u):
        if mode == 2:
            singular_control(y, alpha, u)
        else:
            control_law(y, alpha, u)
            u[index] = upper if mode == 0 else lower
        if secondary >= 0 and second >= 0:
            u[second] = second_upper if secondary == 0 else second_lower

    @numba.njit
    def rate(y, mode, secondary, alpha, out, u):
        arc_control(y, mode, secondary, alpha, u)  # the model functions read y[:dim] and write out[:dim] only
        rhs_at(y, u, alpha, out)
        out[dim] = cost_rate(u, alpha)

    @numba.njit
    def propagate(y0, duration, steps, mode, secondary, alpha):
        size = dim + 1
        y = y0.copy()
        dt = duration / steps
        half, sixth = 0.5 * dt, dt / 6.0
        k1 = np.empty(size)
        k2 = np.empty(size)
        k3 = np.empty(size)
        k4 = np.empty(size)
        tmp = np.empty(size)
        u = np.empty(n_control)
        for _ in range(steps):  # element loops: no temporary arrays inside the step
            rate(y, mode, secondary, alpha, k1, u)
            for i in range(size):
                tmp[i] = y[i] + half * k1[i]
            rate(tmp, mode, secondary, alpha, k2, u)
            for i in range(size):
                tmp[i] = y[i] + half * k2[i]
            rate(tmp, mode, secondary, alpha, k3, u)
            for i in range(size):
                tmp[i] = y[i] + dt * k3[i]
            rate(tmp, mode, secondary, alpha, k4, u)
            for i in range(size):
                y[i] += sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        return y

    @numba.njit
    def control(y, mode, secondary, alpha):
        u = np.empty(n_control)
        arc_control(y[:dim], mode, secondary, alpha, u)
        return u

    return propagate, control


class ArcShooting:
    """Solves ``problem`` (α = 1, a model with a ``singular_arc`` law) with the arcs of ``structure``: a sequence
    of ``MODES`` (each with a secondary mode, 'upper/lower', where the law has a secondary control), singular
    arcs anywhere but first (a bang arc has to lead onto the singular surface)."""

    def __init__(self, *, problem: Problem, structure: tuple[str, ...] = BANG_SINGULAR_BANG,
                 settings: SingularArcSettings | None = None) -> None:
        model = problem.model
        if model.singular_arc is None:
            raise ValueError(f'{model.name} has no singular-arc law')
        if problem.alpha != 1.0:
            raise ValueError(f'singular arcs belong to the bang-bang problem (alpha = 1), not alpha = {problem.alpha}')
        secondary_modes = SECONDARY_MODES if model.singular_arc.secondary_index is not None else ()
        unknown = [mode for mode in structure if split_mode(mode)[0] not in MODES
                   or split_mode(mode)[1] not in (None, *secondary_modes)]
        repeated = any(a == b for a, b in zip(structure, structure[1:]))
        if not structure or unknown or repeated or split_mode(structure[0])[0] == SINGULAR:
            raise ValueError(f'structure {structure}: modes from {MODES} (secondary {secondary_modes}), no two alike '
                             'in a row, not singular first')
        self.problem = problem
        self.model = model
        self.structure = tuple(structure)
        self.settings = settings or SingularArcSettings()
        self.law = model.singular_arc
        self.n = model.n_state
        self.alpha = 1.0
        self._propagate, self._control = _arc_propagator(model)
        self._modes = [_mode_codes(mode) for mode in self.structure]
        self.fixed = list(model.fixed_final_indices)
        self.free = list(model.free_final_indices)
        self.target = model.fixed_target_model_units

    @classmethod
    def for_solution(cls, *, problem: Problem, solution: OptimalSolution) -> 'ArcShooting':
        """The shooting of an extremal's own arc structure (``solution.arcs``)."""
        if not solution.arcs:
            raise ValueError('the solution has no arcs: it comes from the bang-bang shooting')
        return cls(problem=problem, structure=tuple(arc.mode for arc in solution.arcs))

    def _start_and_durations(self, solution: OptimalSolution) -> tuple[np.ndarray, np.ndarray]:
        """(x, λ)(0) and the arc durations of ``solution`` in model units."""
        durations = np.array([arc.end_s - arc.start_s for arc in solution.arcs]) / self.model.time_scale_s
        return np.asarray(solution.nodes[0], dtype=float), durations

    def dense_trajectory(self, solution: OptimalSolution, points: int = 2000
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Times [s], rows of (x [SI], λ) and ∫_0^t L dt at ``points`` + 1 times uniform over [0, t_f] and at the
        arc junctions (as ``MultipleShooting.dense_trajectory`` returns them)."""
        y0, durations = self._start_and_durations(solution)
        times = np.union1d(np.linspace(0.0, durations.sum(), points + 1), np.cumsum(durations)[:-1])
        rows, _ = self._integrate_to(y0, durations, times)
        n, scale = self.n, self.model.time_scale_s
        states = np.hstack((self.model.to_si(rows[:, :n]), rows[:, n:2 * n]))
        return times * scale, states, rows[:, 2 * n] * scale

    def dense_controls(self, solution: OptimalSolution, times_s: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """The control along rows of (x [SI], λ) at ``times_s`` of ``solution`` (``dense_trajectory``): each
        row's arc's own (its bounds, or the singular law), a junction's the arc after it."""
        n = self.n
        ends = np.array([arc.end_s for arc in solution.arcs])
        which = np.minimum(np.searchsorted(ends, np.asarray(times_s, dtype=float), side='right'), len(ends) - 1)
        y = np.hstack((self.model.to_model_units(rows[:, :n]), rows[:, n:2 * n]))
        return np.array([self.control(row, solution.arcs[k].mode) for row, k in zip(y, which)])

    def control_switches(self, solution: OptimalSolution) -> list[tuple[float, int, float, float]]:
        """(time [s], control index, value before, value after) where arcs meet: the bang-bang control's at
        every junction; with a secondary control, each of the two whose value changes there."""
        y0, durations = self._start_and_durations(solution)
        ends = np.cumsum(durations)[:-1]
        rows, _ = self._integrate_to(y0, durations, ends)
        primary, secondary = self.law.control_index, self.law.secondary_index
        out = []
        for k, (t, row) in enumerate(zip(ends, rows)):
            before = self._control(row[:2 * self.n], *self._modes[k], self.alpha)
            after = self._control(row[:2 * self.n], *self._modes[k + 1], self.alpha)
            indices = [primary] if secondary is None else [i for i in (primary, secondary) if before[i] != after[i]]
            out += [(float(t * self.model.time_scale_s), i, float(before[i]), float(after[i])) for i in indices]
        return out

    def control(self, y: np.ndarray, mode: str) -> np.ndarray:
        """The control at ``y`` (x, λ; model units) on an arc of ``mode``: the bang-bang one at its bound, or
        the singular law; the other controls by the model's own law."""
        return self._control(np.asarray(y, dtype=float), *_mode_codes(mode), self.alpha)

    # --- the shooting map ------------------------------------------------------------------------------
    def _steps(self, durations: np.ndarray) -> list[int]:
        return [max(20, math.ceil(abs(d) * self.settings.steps_per_unit)) for d in durations]

    def _junctions(self, y0: np.ndarray, durations: np.ndarray, steps: list[int]) -> list[np.ndarray]:
        """(x, λ, J) at t = 0 and at the end of every arc."""
        y = np.concatenate((y0, [0.0]))
        ends = [y]
        for mode, duration, count in zip(self._modes, durations, steps):
            y = self._propagate(y, float(duration), count, *mode, self.alpha)
            ends.append(y)
        return ends

    def residual(self, z: np.ndarray, x0: np.ndarray, steps: list[int]) -> np.ndarray:
        n, alpha = self.n, self.alpha
        durations = z[n:]
        ends = self._junctions(np.concatenate((x0, z[:n])), durations, steps)
        final = ends[-1][:2 * n]
        u_final = self._control(final, *self._modes[-1], alpha)
        parts = [final[self.fixed] - self.target, final[[n + i for i in self.free]],
                 [self.model.hamiltonian(final, u_final, alpha)]]
        for k in range(1, len(self.structure)):
            y = ends[k][:2 * n]
            (before, second_before), (after, second_after) = map(split_mode, self.structure[k - 1:k + 1])
            if after != before and after == SINGULAR:
                parts.append([self.law.switching(y, alpha), self.law.switching_rate(y, alpha)])
            elif after != before and before != SINGULAR:
                parts.append([self.law.switching(y, alpha)])
            if second_after != second_before:
                parts.append([self.law.secondary_switching(y, alpha)])
        return np.concatenate([np.asarray(p, dtype=float) for p in parts])

    def _reflected_residual(self, z: np.ndarray, x0: np.ndarray, steps: list[int]) -> np.ndarray:
        """``residual`` at the durations' absolute values: a trial step may take an arc's duration through
        zero and back, which a short first arc needs on the way from a direct solution's guess."""
        return self.residual(np.concatenate((z[:self.n], np.abs(z[self.n:]))), x0, steps)

    def _jacobian(self, z: np.ndarray, x0: np.ndarray, steps: list[int]) -> np.ndarray:
        columns = []
        for k in range(z.shape[0]):
            h = self.settings.difference_step * max(1.0, abs(z[k]))
            dz = np.zeros_like(z)
            dz[k] = h
            columns.append((self._reflected_residual(z + dz, x0, steps)
                            - self._reflected_residual(z - dz, x0, steps)) / (2.0 * h))
        return np.column_stack(columns)

    # --- solve -----------------------------------------------------------------------------------------
    def solve(self, *, initial_state: np.ndarray, guess: SingularArcGuess, fit: bool = True,
              max_iterations: int | None = None) -> OptimalSolution:
        """Solve from ``guess``; the returned solution is sampled, measured and checked (``converged``).
        ``fit`` False leaves out the Levenberg-Marquardt start (a guess from a neighbouring extremal is already
        inside Newton's basin: the start costs most of a warm solve, and its ~100 evaluations per unknown most
        of a failed one); ``max_iterations`` caps the Newton steps (default ``settings.max_iterations``)."""
        started = time.perf_counter()
        x_si = np.asarray(initial_state, dtype=float)
        x0 = self.model.to_model_units(x_si)
        z = np.concatenate((np.asarray(guess.costate, dtype=float), np.asarray(guess.durations, dtype=float)))
        if z.shape[0] != self.n + len(self.structure):
            raise ValueError(f'a guess needs {self.n} costates and {len(self.structure)} durations')
        if np.any(z[self.n:] <= 0.0):
            raise ValueError('arc durations must be positive')
        steps = self._steps(z[self.n:])
        evaluations = 0
        if fit:
            start = root(self._reflected_residual, z, args=(x0, steps), method='lm',
                         options={'xtol': 1e-14, 'ftol': 1e-14,
                                  'maxiter': self.settings.fit_evaluations_per_unknown * z.shape[0]})
            z = start.x if np.all(np.isfinite(start.x)) else z
            evaluations = start.nfev
        r = self._reflected_residual(z, x0, steps)
        iterations, message = evaluations, 'maximum iterations reached'  # residual evaluations, then Newton steps
        newton_steps = self.settings.max_iterations if max_iterations is None else max_iterations
        # a guess with a Jacobian (a neighbour's, the same structure): quasi-Newton from it, Broyden's updates
        broyden = (not fit and guess.jacobian is not None
                   and np.shape(guess.jacobian) == (r.shape[0], z.shape[0]))
        jacobian = np.array(guess.jacobian, dtype=float) if broyden else None
        last_jacobian = None
        # a quasi-Newton step costs one residual, a Newton step 2 x (unknowns) + 1: the cap allows more of the first
        for _ in range(newton_steps * (BROYDEN_STEPS_PER_NEWTON_STEP if broyden else 1)):
            norm = float(np.abs(r).max())
            if not np.isfinite(norm):
                message = 'non-finite residual'
                break
            if norm < self.settings.tolerance:
                message = 'converged'
                break
            fresh = jacobian is None
            if fresh:
                jacobian = self._jacobian(z, x0, steps)
            if not np.all(np.isfinite(jacobian)):
                message = 'non-finite Jacobian'
                break
            dz = -np.linalg.lstsq(jacobian, r, rcond=None)[0]
            for damping in (1.0, 0.5, 0.25, 0.1, 0.05, 0.02) if fresh else (1.0,):
                trial = z + damping * dz
                r_trial = self._reflected_residual(trial, x0, steps)
                if np.abs(r_trial).max() < norm:
                    break
            else:
                if fresh:
                    message = 'line search failed'
                    break
                jacobian = None  # a carried Jacobian that does not contract: a fresh one from here
                continue
            last_jacobian = jacobian
            step = trial - z
            if broyden and float(step @ step) > 0.0:  # Broyden's rank-one update, carried to the next step
                jacobian = jacobian + np.outer((r_trial - r) - jacobian @ step, step) / float(step @ step)
                last_jacobian = jacobian
                if not fresh and np.abs(r_trial).max() > 0.5 * norm:
                    jacobian = None  # a carried Jacobian that contracts slowly: a fresh one next
            else:
                jacobian = None
            z, r = trial, r_trial
            iterations += 1
        else:
            if float(np.abs(r).max()) < self.settings.tolerance:
                message = 'converged'
        z = np.concatenate((z[:self.n], np.abs(z[self.n:])))
        durations = z[self.n:]
        converged = message == 'converged'
        solution = OptimalSolution(problem=self.problem.name, converged=converged,
                                   message=f'{"-".join(self.structure)}: {message}', initial_state=x_si,
                                   final_time=float(durations.sum()) * self.model.time_scale_s,
                                   nodes=np.full((self.problem.shooting_segments, 2 * self.n), np.nan),
                                   iterations=iterations, alpha=self.alpha)
        solution.arc_jacobian = last_jacobian
        if converged:
            self._fill(solution, np.concatenate((x0, z[:self.n])), durations)
            violation = self.first_violation(np.concatenate((x0, z[:self.n])), durations)
            if violation is not None:
                solution.converged = False
                solution.message = f'{"-".join(self.structure)}: {violation.message}'
        solution.solve_time_s = time.perf_counter() - started
        return solution

    # --- the stored trajectory --------------------------------------------------------------------------
    def _integrate_to(self, y0: np.ndarray, durations: np.ndarray, times: np.ndarray):
        """(x, λ, J) rows at the model ``times`` (sorted, within [0, t_f]) and the arc index of each row."""
        n_steps = self.settings.steps_per_unit
        rows, arcs = [], []
        y = np.concatenate((y0, [0.0]))
        k = 0
        ends = np.cumsum(durations)
        t = 0.0
        for target in times:
            while k < len(ends) - 1 and target >= ends[k]:
                span = ends[k] - t
                if span > 0.0:
                    y = self._propagate(y, span, max(1, math.ceil(span * n_steps)), *self._modes[k], self.alpha)
                t, k = ends[k], k + 1
            span = target - t
            if span > 0.0:
                y = self._propagate(y, span, max(1, math.ceil(span * n_steps)), *self._modes[k], self.alpha)
                t = target
            rows.append(y.copy())
            arcs.append(k)
        return np.array(rows), np.array(arcs)

    def _fill(self, solution: OptimalSolution, y0: np.ndarray, durations: np.ndarray) -> None:
        n, alpha, model = self.n, self.alpha, self.model
        tf = float(durations.sum())
        samples = self.settings.samples
        sample_times = np.arange(samples) * (tf / samples)
        rows, arcs = self._integrate_to(y0, durations, np.append(sample_times, tf))
        segments = self.problem.shooting_segments
        node_rows, _ = self._integrate_to(y0, durations, np.arange(segments) * (tf / segments))
        solution.nodes = node_rows[:, :2 * n]
        final = rows[-1]
        solution.times = sample_times * model.time_scale_s
        solution.states = model.to_si(rows[:-1, :n])
        solution.costates = rows[:-1, n:2 * n]
        solution.controls = np.array([self._control(row[:2 * n], *self._modes[k], alpha)
                                      for row, k in zip(rows[:-1], arcs[:-1])])
        solution.cost = float(final[2 * n]) * model.time_scale_s
        solution.final_state_error = float(np.abs(final[self.fixed] - self.target).max())
        solution.transversality_error = float(np.abs(final[[n + i for i in self.free]]).max(initial=0.0))
        solution.max_state_defect = 0.0  # single shooting: no nodes to join
        solution.max_costate_defect = 0.0
        hamiltonians = [model.hamiltonian(row[:2 * n], self._control(row[:2 * n], *self._modes[k], alpha), alpha)
                        for row, k in zip(rows, arcs)]
        solution.max_abs_hamiltonian = float(np.abs(hamiltonians).max())
        bounds = np.concatenate(([0.0], np.cumsum(durations))) * model.time_scale_s
        solution.arcs = tuple(Arc(mode=mode, start_s=float(bounds[k]), end_s=float(bounds[k + 1]))
                              for k, mode in enumerate(self.structure))

    # --- the minimum principle along the arcs -----------------------------------------------------------
    def first_violation(self, y0: np.ndarray, durations: np.ndarray, per_arc: int = 200) -> 'Violation | None':
        """The first arc, in time order, where the minimum principle fails on a grid of ``per_arc`` points, and
        the stretch of consecutive failing points there (model time)."""
        n, alpha, law, settings = self.n, self.alpha, self.law, self.settings
        index = law.control_index
        lower, upper = self.model.control_lower[index], self.model.control_upper[index]
        bounds = np.concatenate(([0.0], np.cumsum(durations)))
        grids = [np.linspace(bounds[k], bounds[k + 1], per_arc + 1)[1:-1] for k in range(len(self.structure))]
        rows, _ = self._integrate_to(y0, durations, np.concatenate(grids))  # one pass over the whole extremal
        for k, (arc_mode, times) in enumerate(zip(self.structure, grids)):
            arc_rows = rows[k * (per_arc - 1):(k + 1) * (per_arc - 1), :2 * n]
            failing, message, better = [], None, ()
            mode, secondary = split_mode(arc_mode)
            tail = '' if secondary is None else f'/{secondary}'
            flipped = None if secondary is None else f'{mode}/{LOWER if secondary == UPPER else UPPER}'
            for t, row in zip(times, arc_rows):
                sigma = law.switching(row, alpha)
                reason, modes = None, ()
                if mode == UPPER and sigma > settings.sign_tolerance:
                    reason, modes = f'{arc_mode} arc {k}: sigma {sigma:.3g} > 0', (LOWER + tail, SINGULAR + tail)
                elif mode == LOWER and sigma < -settings.sign_tolerance:
                    reason, modes = f'{arc_mode} arc {k}: sigma {sigma:.3g} < 0', (SINGULAR + tail, UPPER + tail)
                elif mode == SINGULAR:
                    rate = law.switching_rate(row, alpha)
                    u = self.control(row, arc_mode)[index]
                    if max(abs(sigma), abs(rate)) > settings.singular_tolerance:
                        reason = f'singular arc {k}: |sigma| {abs(sigma):.3g}, |sigma rate| {abs(rate):.3g}'
                    elif not lower <= u <= upper:
                        reason = f'singular arc {k}: control {u:.3g} outside [{lower}, {upper}]'
                        modes = (LOWER + tail,) if u < lower else (UPPER + tail,)
                    elif self.kelley_slope(row, secondary=secondary) > 0.0:
                        reason = f'singular arc {k}: Kelley\'s condition fails'
                if reason is None and secondary is not None:
                    second = law.secondary_switching(row, alpha)
                    if (second > settings.sign_tolerance if secondary == UPPER
                            else second < -settings.sign_tolerance):
                        reason, modes = f'{arc_mode} arc {k}: secondary sigma {second:.3g}', (flipped,)
                if reason is not None and message is None:
                    message, better = reason, modes
                if reason is not None:
                    failing.append(t)
                elif failing:
                    break
            if message is not None:
                return Violation(arc=k, message=message, better_modes=better, start=failing[0], end=failing[-1])
        return None

    def repaired(self, solution: OptimalSolution) -> list[tuple[tuple[str, ...], SingularArcGuess]]:
        """Structures that mend the first violation of a shot extremal (``solution`` converged as a shooting
        problem but failed the minimum principle): the failing stretch of its arc becomes an arc of a mode
        the violation asks for (a burn where σ > 0 becomes a coast or a singular arc, a coast where σ < 0 a
        singular arc or a burn, a negative singular thrust a coast), guessed from the solution itself."""
        y0, durations = self._start_and_durations(solution)
        violation = self.first_violation(y0, durations)
        if violation is None:
            return []
        bounds = np.concatenate(([0.0], np.cumsum(durations)))
        k, mode = violation.arc, self.structure[violation.arc]
        out = []
        for new in violation.better_modes:
            pieces = [(mode, violation.start - bounds[k]), (new, violation.end - violation.start),
                      (mode, bounds[k + 1] - violation.end)]
            arcs = merged_arcs([(m, d) for m, d in
                            list(zip(self.structure[:k], durations[:k])) + pieces
                            + list(zip(self.structure[k + 1:], durations[k + 1:])) if d > 0.0])
            if split_mode(arcs[0][0])[0] == SINGULAR:
                arcs = [(UPPER + arcs[0][0][len(SINGULAR):], 1e-3)] + [(arcs[0][0], max(arcs[0][1] - 1e-3, 1e-3))] + arcs[1:]
            structure = tuple(m for m, _ in arcs)
            if structure != self.structure:
                out.append((structure, SingularArcGuess(costate=y0[self.n:].copy(),
                                                        durations=np.array([d for _, d in arcs]))))
        return out

    def kelley_slope(self, y: np.ndarray, step: float = 1e-6, *, secondary: str | None = None) -> float:
        """∂σ̈/∂u of the singular control at ``y`` (≤ 0 for a minimum), by differences of σ̇ along the flow
        at the control's two bounds (σ̈ is affine in it); a secondary control at the bound ``secondary``
        (None: the model's law)."""
        law, alpha, model = self.law, self.alpha, self.model
        index = law.control_index
        values = []
        for mode in (UPPER, LOWER):
            u = self.control(y, mode if secondary is None else f'{mode}/{secondary}')
            flow = np.empty_like(y)
            model.rhs_with_control(y, u, alpha, flow)
            values.append((law.switching_rate(y + step * flow, alpha)
                           - law.switching_rate(y - step * flow, alpha)) / (2.0 * step))
        return (values[0] - values[1]) / (model.control_upper[index] - model.control_lower[index])


def _runs(labels: list[str]) -> list[tuple[str, int, int]]:
    """(label, first index, last index + 1) of each run of equal labels."""
    runs, start = [], 0
    for k in range(1, len(labels) + 1):
        if k == len(labels) or labels[k] != labels[start]:
            runs.append((labels[start], start, k))
            start = k
    return runs


def merged_arcs(arcs: list[tuple[str, float]]) -> list[tuple[str, float]]:
    """Adjacent arcs of one mode joined."""
    out: list[tuple[str, float]] = []
    for mode, duration in arcs:
        if out and out[-1][0] == mode:
            out[-1] = (mode, out[-1][1] + duration)
        else:
            out.append((mode, duration))
    return out


def _without_short_arcs(arcs: list[tuple[str, float]], shortest: float) -> list[tuple[str, float]]:
    """Arcs shorter than ``shortest`` given to the arc after them (the last one's to the one before)."""
    out: list[tuple[str, float]] = []
    carried = 0.0
    for mode, duration in arcs:
        if duration < shortest:
            carried += duration
            continue
        out.append((mode, duration + carried))
        carried = 0.0
    if out and carried:
        out[-1] = (out[-1][0], out[-1][1] + carried)
    return merged_arcs(out) if out else arcs


def structure_variants(arcs: list[tuple[str, float]], final_time: float) -> list[list[tuple[str, float]]]:
    """``arcs`` (mode, duration) as read off a solution, then simpler readings of its low-thrust stretches,
    each also without its arcs shorter than 1 % of the flight (an arc that is vanishing)."""
    variants = [arcs]
    # coasts between singular arcs read as low thrust
    joined = [(SINGULAR if mode == LOWER and 0 < k < len(arcs) - 1 and arcs[k - 1][0] == SINGULAR
               and arcs[k + 1][0] == SINGULAR else mode, duration) for k, (mode, duration) in enumerate(arcs)]
    variants.append(merged_arcs(joined))
    # singular arcs shorter than 5 % of the flight read as part of the arc before them
    variants.append(merged_arcs([(arcs[k - 1][0] if mode == SINGULAR and duration < 0.05 * final_time and k > 0
                              else mode, duration) for k, (mode, duration) in enumerate(arcs)]))
    # one singular arc up to the final burn
    if any(mode == SINGULAR for mode, _ in arcs) and len(arcs) > 1 and arcs[-1][0] == UPPER:
        variants.append([(SINGULAR, sum(d for _, d in arcs[:-1])), arcs[-1]])
    # bang-bang: every singular arc read as a coast
    variants.append(merged_arcs([(LOWER if mode == SINGULAR else mode, duration) for mode, duration in arcs]))
    return [v for variant in variants for v in (variant, _without_short_arcs(variant, 0.01 * final_time))]


def guesses_from_direct(*, problem: Problem, times_s: np.ndarray, controls: np.ndarray, costates: np.ndarray,
                        off_below: float = 5e-4, min_nodes: int = 2) -> list[tuple[tuple[str, ...], SingularArcGuess]]:
    """Arc structures, with guesses, read off a direct solution (times [s], its controls, model-unit costates):
    the structure it shows first, then simpler readings (``structure_variants``), each once.

    Each node is labelled by the bang-bang control's fraction of its range: above 1/2 upper, below ``off_below``
    lower, singular in between; runs shorter than ``min_nodes`` join the run before. A first node above
    ``off_below`` is the collocation's image of a burn shorter than its interval: a first upper arc as long as
    that impulse (fraction × interval). A structure that would start singular starts with a short burn.
    A law with a secondary bang-bang control is read by ``guesses_from_direct_both`` instead.
    """
    model = problem.model
    if model.singular_arc.secondary_index is not None:
        return guesses_from_direct_both(problem=problem, times_s=times_s, controls=controls, costates=costates)
    index = model.singular_arc.control_index
    lower, upper = model.control_lower[index], model.control_upper[index]
    fraction = (np.asarray(controls)[:, index] - lower) / (upper - lower)
    t = np.asarray(times_s, dtype=float) / model.time_scale_s
    interval = t[1] - t[0]
    labels = [UPPER if f > 0.5 else LOWER if f < off_below else SINGULAR for f in fraction[1:]]
    merged: list[list] = []
    for label, first, last in _runs(labels):
        if merged and (last - first < min_nodes or merged[-1][0] == label):
            merged[-1][2] = last
        else:
            merged.append([label, first, last])
    arcs = merged_arcs([(mode, (last - first) * interval) for mode, first, last in merged])
    impulse = fraction[0] * interval if fraction[0] > off_below else 0.0
    results, seen = [], set()
    readings = []
    for variant in structure_variants(arcs, final_time=t[-1]):
        if variant[0][0] != UPPER and (impulse > 0.0 or variant[0][0] == SINGULAR):
            first = impulse if impulse > 0.0 else 1e-3
            readings.append([(UPPER, first), (variant[0][0], variant[0][1] - first)] + variant[1:])
        if variant[0][0] != SINGULAR:
            readings.append(variant)
    for reading in readings:
        structure = tuple(mode for mode, _ in reading)
        durations = np.array([duration for _, duration in reading])
        if structure in seen or np.any(durations <= 0.0):
            continue
        seen.add(structure)
        results.append((structure, SingularArcGuess(costate=np.asarray(costates[0], dtype=float),
                                                    durations=durations)))
    return results


def bang_bang_arcs(*, model, times_s: np.ndarray, rows: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
    """The arc structure of a bang-bang extremal and its arc durations (model time), from the sign of its
    switching function σ along rows of (x [SI], λ) at ``times_s`` (each switch placed where σ, linearly
    interpolated, crosses 0)."""
    n = model.n_state
    law = model.singular_arc
    y = np.hstack((model.to_model_units(rows[:, :n]), rows[:, n:2 * n]))
    sigma = np.array([law.switching(row, 1.0) for row in y])
    t = np.asarray(times_s, dtype=float) / model.time_scale_s
    burning = sigma < 0.0
    structure, cuts = [UPPER if burning[0] else LOWER], [0.0]
    for k in np.flatnonzero(burning[1:] != burning[:-1]):
        cuts.append(t[k] + (t[k + 1] - t[k]) * sigma[k] / (sigma[k] - sigma[k + 1]))
        structure.append(UPPER if burning[k + 1] else LOWER)
    cuts.append(t[-1])
    return tuple(structure), np.diff(cuts)


def structure_births(*, structure: tuple[str, ...], unknowns: np.ndarray, n_state: int, seed_duration: float = 1e-3
                     ) -> list[tuple[tuple[str, ...], np.ndarray]]:
    """The structures a small change of the initial state can turn ``structure`` into, each with its unknowns
    (λ(0), then the arc durations, model units) started from ``unknowns``: the opposite bang arc born at
    t = 0 (``seed_duration`` long), and each bang arc away from the singular ones turning singular (its
    second half; a first coast as a short burn onto a singular arc, or its second half), and a singular arc
    that ends in a short arc of the other bang mode before the bang arc after it."""
    costate, durations = unknowns[:n_state], unknowns[n_state:]
    opposite = LOWER if structure[0] == UPPER else UPPER
    readings = [[(opposite, seed_duration), (structure[0], durations[0] - seed_duration)]
                + list(zip(structure[1:], durations[1:]))]
    for k, mode in enumerate(structure):
        if SINGULAR in (mode, *structure[max(0, k - 1):k + 2]):
            continue
        before, after = list(zip(structure[:k], durations[:k])), list(zip(structure[k + 1:], durations[k + 1:]))
        pieces = [[(mode, durations[k] / 2.0), (SINGULAR, durations[k] / 2.0)]]
        if k == 0 and mode == LOWER:
            pieces.insert(0, [(UPPER, seed_duration), (SINGULAR, durations[0] - seed_duration)])
        readings += [before + piece + after for piece in pieces]
    for k, mode in enumerate(structure[:-1]):  # a singular arc that leaves the surface early: a bang arc after it
        if mode == SINGULAR and structure[k + 1] != SINGULAR:
            inserted = LOWER if structure[k + 1] == UPPER else UPPER
            readings.append(list(zip(structure[:k], durations[:k]))
                            + [(SINGULAR, durations[k] - seed_duration), (inserted, seed_duration)]
                            + list(zip(structure[k + 1:], durations[k + 1:])))
    out, seen = [], {tuple(structure)}
    for reading in readings:
        modes = tuple(mode for mode, _ in reading)
        lengths = np.array([d for _, d in reading])
        if modes in seen or np.any(lengths <= 0.0) or any(a == b for a, b in zip(modes, modes[1:])):
            continue
        seen.add(modes)
        out.append((modes, np.concatenate((costate, lengths))))
    return out



def _label_readings(*, labels: list[str], t: np.ndarray, costate: np.ndarray, shortest: float,
                    tiny: float = 0.0) -> list[tuple[tuple[str, ...], SingularArcGuess]]:
    """Arc structures with guesses from arc-mode ``labels`` at model times ``t`` (each change placed midway
    between its two samples): with every arc shorter than ``tiny`` (model time: a lone sample where the direct
    control passes near a bound) given away (``_without_short_arcs``) and its short pulses of the secondary
    control moved across the switches of the other (``_with_pulses``), the same without the move, the reading
    as it is, with the singular arcs shorter than ``shortest`` × t_f (a fast pass between the bounds) given to
    the arc after them, and with every arc shorter than ``shortest`` × t_f given away; a reading that ends on a
    singular arc ends instead with a bang arc ``tiny``/2 long, at the lower bound, then at the upper one; each
    once, none starting singular (a start on the singular surface: ``IndirectSolver.solve_time_optimal``)."""
    cuts = [0.0] + [0.5 * (t[k - 1] + t[k]) for k in range(1, len(labels)) if labels[k] != labels[k - 1]] + [t[-1]]
    modes = [label for k, label in enumerate(labels) if k == 0 or label != labels[k - 1]]
    arcs = list(zip(modes, np.diff(cuts)))
    short = shortest * t[-1]
    without_short_singular = list(arcs)
    for k, (mode, d) in enumerate(without_short_singular[:-1]):
        if split_mode(mode)[0] == SINGULAR and d < short:
            without_short_singular[k] = (mode, 0.0)
            without_short_singular[k + 1] = (without_short_singular[k + 1][0], without_short_singular[k + 1][1] + d)
    clean = _without_short_arcs(arcs, tiny)
    readings = [_with_pulses(clean, tiny), clean, arcs, merged_arcs([a for a in without_short_singular if a[1] > 0.0]),
                _without_short_arcs(arcs, short)]
    ended = []  # a singular arc to t_f is one condition too many: a short bang arc of each bound after it
    for reading in readings:
        (last, second), length = split_mode(reading[-1][0]), reading[-1][1]
        if last != SINGULAR or length <= tiny:
            ended.append(reading)
            continue
        tail = '' if second is None else f'/{second}'
        ended += [reading[:-1] + [(reading[-1][0], length - 0.5 * tiny), (bound + tail, 0.5 * tiny)]
                  for bound in (LOWER, UPPER)]
    results, seen = [], set()
    for reading in ended:
        structure = tuple(mode for mode, _ in reading)
        durations = np.array([d for _, d in reading])
        if (structure in seen or np.any(durations <= 0.0) or split_mode(structure[0])[0] == SINGULAR
                or any(a == b for a, b in zip(structure, structure[1:]))):
            continue
        seen.add(structure)
        results.append((structure, SingularArcGuess(costate=np.asarray(costate, dtype=float).copy(),
                                                    durations=durations)))
    return results


def _with_pulses(arcs: list[tuple[str, float]], pulse: float) -> list[tuple[str, float]]:
    """``arcs`` with a pulse of the secondary control's upper bound, ``pulse`` long on each side, across every
    switch of the singular-arc control between its bounds where the secondary one is at its lower bound on
    both sides (QUAD-TOC: a brief full thrust where u2 reverses, which a direct solution shows as a node or
    two on one side of the switch): pulses under 3 ``pulse`` between two arcs at the lower bound are given to
    the arc after them first."""
    kept: list[tuple[str, float]] = []
    carried = 0.0
    for k, (mode, duration) in enumerate(arcs):
        lower_around = (0 < k < len(arcs) - 1 and split_mode(arcs[k - 1][0])[1] == LOWER
                        and split_mode(arcs[k + 1][0])[1] == LOWER)
        if split_mode(mode)[1] == UPPER and duration < 3.0 * pulse and lower_around:
            carried += duration
            continue
        kept.append((mode, duration + carried))
        carried = 0.0
    arcs = merged_arcs(kept)
    out = list(arcs)
    for k in range(len(arcs) - 2, -1, -1):
        (before, second_before), (after, second_after) = split_mode(arcs[k][0]), split_mode(arcs[k + 1][0])
        if ({before, after} == {UPPER, LOWER} and second_before == second_after == LOWER
                and min(arcs[k][1], arcs[k + 1][1]) > 2.0 * pulse):
            out[k:k + 2] = [(arcs[k][0], arcs[k][1] - pulse), (f'{before}/{UPPER}', pulse),
                            (f'{after}/{UPPER}', pulse), (arcs[k + 1][0], arcs[k + 1][1] - pulse)]
    return out


def _secondary_label(model, control: float) -> str:
    """'upper' or 'lower': the half of the secondary control's range that ``control`` lies in."""
    index = model.singular_arc.secondary_index
    middle = 0.5 * (model.control_lower[index] + model.control_upper[index])
    return UPPER if control > middle else LOWER


def guesses_from_direct_both(*, problem: Problem, times_s: np.ndarray, controls: np.ndarray, costates: np.ndarray,
                             bound_band: float = 1e-3, shortest: float = 0.02, tiny_intervals: float = 1.25
                             ) -> list[tuple[tuple[str, ...], SingularArcGuess]]:
    """``guesses_from_direct`` for a law with a secondary bang-bang control (QUAD-TOC): each node labelled by
    the singular-arc control (within ``bound_band`` of its range from a bound: that bound, else singular) and
    the secondary one (the half of its range it lies in), read by ``_label_readings`` (tiny: arcs of fewer
    than ``tiny_intervals`` intervals); λ(0) from the direct solution's multipliers (model units)."""
    model = problem.model
    law = model.singular_arc
    index = law.control_index
    lower, upper = model.control_lower[index], model.control_upper[index]
    band = bound_band * (upper - lower)
    controls = np.asarray(controls, dtype=float)
    labels = [(UPPER if u[index] >= upper - band else LOWER if u[index] <= lower + band else SINGULAR)
              + '/' + _secondary_label(model, u[law.secondary_index]) for u in controls]
    t = np.asarray(times_s, dtype=float) / model.time_scale_s
    return _label_readings(labels=labels, t=t, costate=np.asarray(costates)[0], shortest=shortest,
                           tiny=tiny_intervals * (t[1] - t[0]))

