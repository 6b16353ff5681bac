"""Indirect multiple shooting for free-final-time landing problems.

Everything here is in the model's units (``LandingModel`` docstring); the solution it returns is
converted back to SI (times, states, cost) in ``fill_trajectory``, the one place where that happens.

Unknowns z = (t_f, λ0, y_1, …, y_{N-1}) with y_k = (x, λ)(t_k), t_k = k t_f / N. Residuals: continuity
y_k(t_{k+1}) - y_{k+1} at the N-1 inner nodes, x_i(t_f) - x_target,i for the fixed final states and
λ_i(t_f) = 0 for the free ones (transversality: the mass), and H(t_f) = 0 (free final time).
Multiple shooting because the attitude subsystem is a saddle: over a QUAD landing its growth is about
e^28, so one forward integration from the exact λ0 misses the target by metres (ERRATA.md).
Each segment is integrated at a fixed step (RK4 or an 8th-order Runge-Kutta, ``kernels``); the Jacobian
is block-sparse and comes from forward differences of the segment maps, all segments integrated in one
compiled batch. Newton steps are damped by backtracking on a weighted max-norm of the residual; after a
step that cuts the residual by ``keep_jacobian_below`` or more, the next step reuses the factorised
Jacobian (a chord step).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from lander_guidance.optimal.kernels import check_integrator, kernels_for
from lander_guidance.optimal.solution import OptimalSolution
from lander_sim.problems import Problem


@dataclass(frozen=True, kw_only=True)
class ShootingConfig:
    """Discretisation and Newton settings of the multiple-shooting solver."""

    segments: int = 10
    steps_per_segment: int = 200
    integrator: str = 'rk4'  # the fixed-step stepper, one of ``kernels.INTEGRATORS``
    samples: int = 100
    max_iterations: int = 30
    tolerance: float = 1e-10
    difference_step: float = 1e-6
    keep_jacobian_below: float = 0.5  # reuse the Jacobian after a step that cut the residual by this factor

    def __post_init__(self) -> None:
        if self.segments < 1 or self.steps_per_segment < 1:
            raise ValueError('segments and steps_per_segment must be positive')
        check_integrator(self.integrator)
        if self.samples % self.segments or self.steps_per_segment % (self.samples // self.segments):
            raise ValueError('samples must be a multiple of segments, and steps_per_segment a multiple of '
                             'samples / segments, so that samples fall on the integration grid')


@dataclass(kw_only=True)
class ShootingGuess:
    """A starting point: the final time (model units) and the state-costate at the N nodes (N, 2 n_state).

    ``jacobian``, when given, is the shooting Jacobian of a neighbouring solve (``OptimalSolution.jacobian``):
    Newton starts with it instead of a fresh finite-difference one, and refreshes it as soon as a step
    fails to reduce the residual, so a poor one costs one residual evaluation, not the answer.
    """

    final_time: float
    nodes: np.ndarray
    jacobian: np.ndarray | None = None


class MultipleShooting:
    """Newton's method on the multiple-shooting conditions of ``problem``."""

    def __init__(self, *, problem: Problem, config: ShootingConfig | None = None,
                 alpha: float | None = None) -> None:
        self.problem = problem
        self.model = problem.model
        self.config = config or ShootingConfig()
        self.alpha = problem.alpha if alpha is None else float(alpha)
        self.kernels = kernels_for(problem.model, self.config.integrator)
        self.n = problem.model.n_state
        self.fixed = np.array(self.model.fixed_final_indices, dtype=int)
        self.free = np.array(self.model.free_final_indices, dtype=int)
        # terminal rows: the fixed states, then the costates of the free ones (indices into (x, λ))
        self.terminal_rows = np.concatenate((self.fixed, self.n + self.free)).astype(int)
        self.terminal_values = np.concatenate((self.model.fixed_target_model_units, np.zeros(len(self.free))))
        self.time_scale = self.model.time_scale_s

    # --- unknowns <-> nodes ------------------------------------------------------------------
    def pack(self, guess: ShootingGuess) -> np.ndarray:
        return np.concatenate(([guess.final_time], guess.nodes[0, self.n:], guess.nodes[1:].ravel()))

    def unpack(self, z: np.ndarray, initial_state: np.ndarray) -> tuple[float, np.ndarray]:
        n, segments = self.n, self.config.segments
        nodes = np.empty((segments, 2 * n))
        nodes[0, :n] = initial_state
        nodes[0, n:] = z[1:1 + n]
        nodes[1:] = z[1 + n:].reshape(segments - 1, 2 * n)
        return float(z[0]), nodes

    # --- residuals and Jacobian ----------------------------------------------------------------
    def _residual_from_ends(self, nodes: np.ndarray, ends: np.ndarray) -> np.ndarray:
        defects = (ends[:-1] - nodes[1:]).ravel()
        terminal = ends[-1, self.terminal_rows] - self.terminal_values
        hamiltonian = self.kernels.hamiltonian(ends[-1], self.alpha)
        return np.concatenate((defects, terminal, [hamiltonian]))

    def residual(self, z: np.ndarray, initial_state: np.ndarray) -> np.ndarray:
        final_time, nodes = self.unpack(z, initial_state)
        k, cfg = self.kernels, self.config
        durations = np.full(cfg.segments, final_time / cfg.segments)
        ends = k.propagate_batch(nodes, durations, cfg.steps_per_segment, self.alpha)
        return self._residual_from_ends(nodes, ends[:, :2 * self.n])

    def residual_and_jacobian(self, z: np.ndarray, initial_state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residual r(z) and its forward-difference Jacobian, exploiting the block structure."""
        n, cfg, alpha = self.n, self.config, self.alpha
        final_time, nodes = self.unpack(z, initial_state)
        h = final_time / cfg.segments
        dim = 2 * n
        # batch rows, per segment: the nominal start, one perturbed start per free component, and dt_f
        free = [list(range(n, dim))] + [list(range(dim))] * (cfg.segments - 1)
        dt_step = cfg.difference_step * max(1.0, final_time)
        starts, durations, steps = [], [], []
        for seg in range(cfg.segments):
            starts.append(nodes[seg])
            durations.append(h)
            for component in free[seg]:
                step = cfg.difference_step * max(1.0, abs(nodes[seg, component]))
                perturbed = nodes[seg].copy()
                perturbed[component] += step
                starts.append(perturbed)
                durations.append(h)
                steps.append(step)
            starts.append(nodes[seg])
            durations.append((final_time + dt_step) / cfg.segments)
        ends_all = self.kernels.propagate_batch(np.array(starts), np.array(durations),
                                                cfg.steps_per_segment, alpha)[:, :dim]
        m = z.shape[0]
        jac = np.zeros((m, m))
        ends = np.empty((cfg.segments, dim))
        row_cursor = 0
        step_cursor = 0
        for seg in range(cfg.segments):
            base = ends_all[row_cursor]
            ends[seg] = base
            columns = ([1 + i for i in range(n)] if seg == 0
                       else [1 + n + (seg - 1) * dim + i for i in range(dim)])
            derivative = np.empty((dim, len(columns) + 1))
            for j in range(len(columns)):
                derivative[:, j] = (ends_all[row_cursor + 1 + j] - base) / steps[step_cursor + j]
            derivative[:, -1] = (ends_all[row_cursor + 1 + len(columns)] - base) / dt_step
            step_cursor += len(columns)
            if seg < cfg.segments - 1:
                rows = slice(seg * dim, (seg + 1) * dim)
                jac[rows, columns] = derivative[:, :-1]
                jac[rows, 0] = derivative[:, -1]
                next_columns = slice(1 + n + seg * dim, 1 + n + (seg + 1) * dim)
                jac[rows, next_columns] -= np.eye(dim)
            else:
                rows = slice(seg * dim, seg * dim + n)
                jac[rows, columns] = derivative[self.terminal_rows, :-1]
                jac[rows, 0] = derivative[self.terminal_rows, -1]
                # H(t_f) row: chain rule through the end state, gradient of H by central differences
                grad = self._hamiltonian_gradient(base)
                jac[-1, columns] = grad @ derivative[:, :-1]
                jac[-1, 0] = grad @ derivative[:, -1]
            row_cursor += len(columns) + 2
        return self._residual_from_ends(nodes, ends), jac

    def tangent_guess(self, *, previous: OptimalSolution, initial_state: np.ndarray) -> ShootingGuess | None:
        """First-order prediction of the extremal from SI ``initial_state``, from the neighbouring solution
        ``previous`` of this same problem and its last Jacobian J: z = z_prev - J⁻¹ (∂r/∂x0) Δx0.

        Only the first segment's continuity rows depend on x0; their sensitivity takes n forward-difference
        propagations of that one segment. None when the prediction is not available (single shooting, no
        or a mismatched Jacobian, a singular one).
        """
        n, dim, cfg = self.n, 2 * self.n, self.config
        jac = previous.jacobian
        if cfg.segments < 2 or previous.alpha != self.alpha or previous.nodes.shape != (cfg.segments, dim):
            return None
        final_time = previous.final_time / self.time_scale
        z_previous = self.pack(ShootingGuess(final_time=final_time, nodes=previous.nodes))
        if jac is None or jac.shape != (z_previous.shape[0],) * 2:
            return None
        factors = self._factor(jac)
        if factors is None:
            return None
        start = previous.nodes[0]
        steps = cfg.difference_step * np.maximum(1.0, np.abs(start[:n]))
        starts = np.repeat(start[None, :], n + 1, axis=0)
        starts[1:, :n] += np.diag(steps)
        ends = self.kernels.propagate_batch(starts, np.full(n + 1, final_time / cfg.segments),
                                            cfg.steps_per_segment, self.alpha)[:, :dim]
        shift = self.model.to_model_units(np.asarray(initial_state, dtype=float)) - start[:n]
        forcing = np.zeros(z_previous.shape[0])
        forcing[:dim] = ((ends[1:] - ends[0]).T / steps) @ shift
        z = z_previous - scipy.linalg.lu_solve(factors, forcing)
        if not (np.all(np.isfinite(z)) and z[0] > 0.0):
            return None
        predicted_time, nodes = self.unpack(z, start[:n] + shift)
        return ShootingGuess(final_time=predicted_time, nodes=nodes, jacobian=jac)

    def _hamiltonian_gradient(self, y: np.ndarray) -> np.ndarray:
        alpha = self.alpha
        grad = np.empty_like(y)
        for i in range(y.shape[0]):
            step = 1e-6 * max(1.0, abs(y[i]))
            up, down = y.copy(), y.copy()
            up[i] += step
            down[i] -= step
            grad[i] = (self.kernels.hamiltonian(up, alpha) - self.kernels.hamiltonian(down, alpha)) / (2 * step)
        return grad

    # --- Newton ---------------------------------------------------------------------------------
    @staticmethod
    def _factor(jac: np.ndarray):
        try:
            return scipy.linalg.lu_factor(jac, check_finite=True)
        except (ValueError, np.linalg.LinAlgError):
            return None

    @staticmethod
    def _step(factors, jac: np.ndarray, r: np.ndarray) -> np.ndarray:
        if factors is not None:
            dz = scipy.linalg.lu_solve(factors, -r)
            if np.all(np.isfinite(dz)):
                return dz
        return np.linalg.lstsq(jac, -r, rcond=None)[0]

    def _line_search(self, z: np.ndarray, dz: np.ndarray, norm: float, x0: np.ndarray):
        """Backtracking on the weighted max-norm; (z, r, norm) of the accepted point or (None, None, None)."""
        step = 1.0
        while step >= 1.0 / 1024:
            trial = z + step * dz
            if trial[0] > 0.0:
                r_trial = self.residual(trial, x0)
                trial_norm = np.abs(r_trial * self._scale(trial, x0)).max()
                if np.isfinite(trial_norm) and trial_norm < (1.0 - 1e-4 * step) * norm:
                    return trial, r_trial, trial_norm
            step *= 0.5
        return None, None, None

    def _scale(self, z: np.ndarray, initial_state: np.ndarray) -> np.ndarray:
        """Residual weights: costate rows relative to the costate magnitude, the rest absolute."""
        _, nodes = self.unpack(z, initial_state)
        n, dim = self.n, 2 * self.n
        weights = np.ones(z.shape[0])
        for seg in range(self.config.segments - 1):
            weights[seg * dim + n:(seg + 1) * dim] = 1.0 / max(1.0, np.abs(nodes[seg + 1, n:]).max())
        weights[-1] = 1.0 / max(1.0, np.abs(nodes[:, n:]).max())
        return weights

    def solve(self, *, initial_state: np.ndarray, guess: ShootingGuess) -> OptimalSolution:
        """Newton with backtracking from ``guess`` (model units) for the SI ``initial_state``; the returned
        solution carries its own figures of merit."""
        started = time.perf_counter()
        x_si = np.asarray(initial_state, dtype=float)
        x0 = self.model.to_model_units(x_si)
        nodes0 = np.array(guess.nodes, dtype=float)
        nodes0[0, :self.n] = x0
        z = self.pack(ShootingGuess(final_time=guess.final_time, nodes=nodes0))
        message = 'maximum iterations reached'
        converged = False
        iterations = 0
        carried = guess.jacobian is not None and guess.jacobian.shape == (z.shape[0], z.shape[0])
        if carried:
            r, jac = self.residual(z, x0), guess.jacobian
            factors, fresh, jacobians = self._factor(jac), False, 0
        else:
            r, jac = self.residual_and_jacobian(z, x0)
            factors, fresh, jacobians = self._factor(jac), True, 1
        for iterations in range(1, self.config.max_iterations + 1):
            weights = self._scale(z, x0)
            norm = np.abs(r * weights).max()
            if not np.isfinite(norm):
                message = 'non-finite residual'
                break
            dz = self._step(factors, jac, r)
            trial, r_trial, trial_norm = self._line_search(z, dz, norm, x0)
            if trial is None:
                if not fresh:  # a kept Jacobian went stale: refresh it and try again
                    r, jac = self.residual_and_jacobian(z, x0)
                    factors, fresh, jacobians = self._factor(jac), True, jacobians + 1
                    continue
                message = 'line search failed'
                break
            step_taken = trial - z
            z = trial
            if trial_norm < self.config.tolerance:
                converged = True
                message = 'converged'
                break
            if trial_norm < self.config.keep_jacobian_below * norm:
                # strong contraction: keep the Jacobian, with Broyden's rank-one correction along the step
                # (the secant condition J dz = dr), so that a kept one converges superlinearly
                jac = jac + np.outer(r_trial - r - jac @ step_taken, step_taken / (step_taken @ step_taken))
                factors, r, fresh = self._factor(jac), r_trial, False
            else:
                r, jac = self.residual_and_jacobian(z, x0)
                factors, fresh, jacobians = self._factor(jac), True, jacobians + 1
        final_time, nodes = self.unpack(z, x0)
        solution = OptimalSolution(problem=self.problem.name, converged=converged, message=message,
                                   initial_state=x_si, final_time=final_time * self.time_scale, nodes=nodes,
                                   iterations=iterations, jacobian_evaluations=jacobians, alpha=self.alpha,
                                   jacobian=jac)
        if converged:
            self.fill_trajectory(solution)
        solution.solve_time_s = time.perf_counter() - started
        return solution

    def model_time(self, solution: OptimalSolution) -> float:
        """t_f of ``solution`` in model units."""
        return solution.final_time / self.time_scale

    def dense_trajectory(self, solution: OptimalSolution) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every integration grid point of the extremal: times [s], rows of (x [SI], λ [model units]),
        and ∫_0^t L dt (t in s, the cost unit of ``OptimalSolution.cost``)."""
        cfg, n = self.config, self.n
        h = self.model_time(solution) / cfg.segments
        rows, offset = [], 0.0
        for seg in range(cfg.segments):
            grid = self.kernels.sample(solution.nodes[seg], h, cfg.steps_per_segment, self.alpha, 1)
            grid[:, 2 * n] += offset
            offset = grid[-1, 2 * n]
            rows.append(grid if seg == cfg.segments - 1 else grid[:-1])
        grid = np.concatenate(rows)
        times = np.arange(grid.shape[0]) * (h / cfg.steps_per_segment) * self.time_scale
        states = np.hstack((self.model.to_si(grid[:, :n]), grid[:, n:2 * n]))
        return times, states, grid[:, 2 * n] * self.time_scale

    def dense_controls(self, rows: np.ndarray) -> np.ndarray:
        """u* along rows of (x [SI], λ) as ``dense_trajectory`` returns them."""
        n = self.n
        model_rows = np.hstack((self.model.to_model_units(rows[:, :n]), rows[:, n:2 * n]))
        return np.array([self.kernels.control(y, self.alpha) for y in model_rows])

    # --- the stored trajectory and its figures of merit --------------------------------------------
    def fill_trajectory(self, solution: OptimalSolution) -> None:
        """Sample the extremal uniformly in time, integrate its cost, and measure its errors.

        Errors in model units (the acceptance criteria's); times, states and cost converted to SI."""
        cfg, n, alpha, k = self.config, self.n, self.alpha, self.kernels
        per_segment = cfg.samples // cfg.segments
        every = cfg.steps_per_segment // per_segment
        h = self.model_time(solution) / cfg.segments
        grid_rows, cost, ends = [], 0.0, []
        for seg in range(cfg.segments):
            grid = k.sample(solution.nodes[seg], h, cfg.steps_per_segment, alpha, every)
            grid_rows.append(grid[:-1, :2 * n])
            ends.append(grid[-1, :2 * n])
            cost += grid[-1, 2 * n]
        samples = np.concatenate(grid_rows)
        ends = np.array(ends)
        solution.times = np.arange(cfg.samples) * (solution.final_time / cfg.samples)
        solution.states = self.model.to_si(samples[:, :n])
        solution.costates = samples[:, n:]
        solution.controls = np.array([k.control(y, alpha) for y in samples])
        solution.cost = cost * self.time_scale
        defects = ends[:-1] - solution.nodes[1:]
        solution.max_state_defect = float(np.abs(defects[:, :n]).max(initial=0.0))
        solution.max_costate_defect = float(np.abs(defects[:, n:]).max(initial=0.0))
        solution.final_state_error = float(np.abs(ends[-1, self.fixed] - self.terminal_values[:len(self.fixed)])
                                           .max(initial=0.0))
        solution.transversality_error = float(np.abs(ends[-1, n + self.free]).max(initial=0.0))
        hamiltonians = [k.hamiltonian(y, alpha) for y in samples[::2]] + [k.hamiltonian(ends[-1], alpha)]
        solution.max_abs_hamiltonian = float(np.abs(hamiltonians).max())
