"""Compiled kernels for the indirect method: fixed-step Runge-Kutta of the state-costate system that
stops at switches.

The right-hand side comes from the model (``augmented_rhs``, written once on scalars) and is compiled
with numba. Integration is on a uniform grid (scaled with the segment length, so that shooting
residuals are smooth in the unknowns); a step across which a switching function changes sign is
split at its root (regula falsi), so that the kinks of the saturated control keep the stepper at its
order instead of the 2nd order one gets by stepping over them. At α = 1 the model's bang-bang controls
(``LandingModel.bang_bang_controls``) are held, within each step, at their value on the current arc
(``rhs_with_control``), and a switch is detected and located on that arc: the arc is continued
exactly to the switching surface, no Runge-Kutta stage mixes two arcs, and the end state stays a
smooth function of the initial one (which Newton's method needs).
The integrated vector is (x, λ, J) with J̇ = L(u*): the running cost comes out of the same integration.

Two steppers (``INTEGRATORS``): classical RK4 ('rk4'), and the 8th-order Runge-Kutta of Dormand and
Prince ('rk8': the 12 stages of DOP853's 8th-order solution, scipy's coefficients, at a fixed step and
without the error estimate). A step of 'rk8' costs 3 of 'rk4', but on QUAD-QC 20 of its steps per segment
keep |H| lower than 150 of RK4's, for 0.43 of the time per residual (``problems.py``).
"""
from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numba
import numpy as np
from scipy.integrate._ivp import dop853_coefficients

from lander_sim.models import LandingModel


def _dop853_tableau() -> tuple[np.ndarray, np.ndarray]:
    """(A, b) of the 12-stage 8th-order solution of DOP853 (scipy's coefficients; the system is
    autonomous, so the nodes c are not needed)."""
    stages = dop853_coefficients.N_STAGES
    return (np.ascontiguousarray(dop853_coefficients.A[:stages, :stages], dtype=float),
            np.ascontiguousarray(dop853_coefficients.B, dtype=float))


INTEGRATORS = ('rk4', 'rk8')  # the fixed-step steppers of ``kernels_for``; the order is in the name


def check_integrator(name: str) -> None:
    """ValueError unless ``name`` is one of ``INTEGRATORS``."""
    if name not in INTEGRATORS:
        raise ValueError(f'unknown integrator {name!r}: one of {", ".join(INTEGRATORS)}')


class Kernels(NamedTuple):
    propagate: object  # (y0 (2n,), duration, steps, alpha) -> (x, λ, J)(duration)  (2n+1,)
    propagate_batch: object  # (Y0 (B, 2n), durations (B,), steps, alpha) -> (B, 2n+1)
    sample: object  # (y0, duration, steps, alpha, every) -> (steps // every + 1, 2n+1) grid rows
    hamiltonian: object  # (y, alpha) -> H under u*(y)
    control: object  # (y, alpha) -> u*(y)
    switching: object  # (y, alpha) -> the model's switching functions at y


@lru_cache(maxsize=None)
def kernels_for(model: LandingModel, integrator: str = 'rk4') -> Kernels:
    """Compile (once per process, model and integrator) the integration kernels of ``model``, stepping
    with ``integrator`` (one of ``INTEGRATORS``)."""
    check_integrator(integrator)
    rhs_at = numba.njit(model.rhs_with_control)
    control_law = numba.njit(model.optimal_control)
    hamiltonian_of = numba.njit(model.hamiltonian)
    cost_rate = numba.njit(model.running_cost)
    switching = numba.njit(model.switching_functions)
    n_control = model.n_control
    n_switch = model.n_switching
    dim = 2 * model.n_state
    bang_bang = np.zeros(n_control, dtype=np.bool_)
    for i in model.bang_bang_controls:
        bang_bang[i] = True

    @numba.njit
    def full_rhs(y, alpha, out, u, frozen, held):
        """(ẋ, λ̇, L) at y under u*(y), with the components where ``frozen`` is set held at ``held``."""
        control_law(y[:dim], alpha, u)
        for i in range(n_control):
            if frozen[i]:
                u[i] = held[i]
        rhs_at(y[:dim], u, alpha, out[:dim])
        out[dim] = cost_rate(u, alpha)

    @numba.njit
    def rk4_step(y, dt, alpha, out, work, frozen, held):
        """One RK4 step from y into out; work is (6, dim+1) scratch."""
        k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
        u = work[5, :n_control]
        full_rhs(y, alpha, k1, u, frozen, held)
        for i in range(dim + 1):
            tmp[i] = y[i] + 0.5 * dt * k1[i]
        full_rhs(tmp, alpha, k2, u, frozen, held)
        for i in range(dim + 1):
            tmp[i] = y[i] + 0.5 * dt * k2[i]
        full_rhs(tmp, alpha, k3, u, frozen, held)
        for i in range(dim + 1):
            tmp[i] = y[i] + dt * k3[i]
        full_rhs(tmp, alpha, k4, u, frozen, held)
        for i in range(dim + 1):
            out[i] = y[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])

    tableau_a, tableau_b = _dop853_tableau()
    stages = tableau_b.shape[0]

    @numba.njit
    def tableau_step(y, dt, alpha, out, work, frozen, held):
        """One step of the explicit Runge-Kutta (tableau_a, tableau_b) from y into out; the stage
        derivatives in work[:stages], the stage point in work[stages], u in work[stages + 1]."""
        tmp = work[stages]
        u = work[stages + 1, :n_control]
        for s in range(stages):
            for i in range(dim + 1):
                acc = 0.0
                for j in range(s):
                    acc += tableau_a[s, j] * work[j, i]
                tmp[i] = y[i] + dt * acc
            full_rhs(tmp, alpha, work[s], u, frozen, held)
        for i in range(dim + 1):
            acc = 0.0
            for s in range(stages):
                acc += tableau_b[s] * work[s, i]
            out[i] = y[i] + dt * acc

    if integrator == 'rk8':
        step, work_rows = tableau_step, stages + 2
    else:
        step, work_rows = rk4_step, 6

    @numba.njit
    def first_crossing(y, dt, alpha, s0, s1, work, trial, s_trial, frozen, held):
        """Fraction of the step at the earliest sign change of a switching function (regula falsi)."""
        best = 1.0
        for j in range(n_switch):
            if (s0[j] < 0.0) == (s1[j] < 0.0) or s0[j] == 0.0:  # a step that starts on a surface leaves it
                continue
            lo, hi = 0.0, 1.0
            f_lo, f_hi = s0[j], s1[j]
            side = 0
            for _ in range(60):
                frac = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
                step(y, frac * dt, alpha, trial, work, frozen, held)
                switching(trial[:dim], alpha, s_trial)
                f = s_trial[j]
                if f == 0.0:
                    # on the surface to rounding: the root, where moving lo would stall the bracket. The
                    # sub-step must still end past it (the next arc's bang-bang value is read there): step
                    # out from the root until the sign is the far end's, at worst back to hi
                    past, delta = hi, 4e-16
                    for _out in range(30):
                        past = min(frac + delta, hi)
                        step(y, past * dt, alpha, trial, work, frozen, held)
                        switching(trial[:dim], alpha, s_trial)
                        if s_trial[j] != 0.0 and (s_trial[j] < 0.0) == (f_hi < 0.0):
                            break
                        delta *= 4.0
                    hi = past
                    break
                if (f < 0.0) == (f_lo < 0.0):
                    lo, f_lo = frac, f
                    if side == -1:
                        f_hi *= 0.5
                    side = -1
                else:
                    hi, f_hi = frac, f
                    if side == 1:
                        f_lo *= 0.5
                    side = 1
                if abs(f) < 1e-14 * (1.0 + abs(s0[j]) + abs(s1[j])) and hi == frac:
                    break  # at the root to rounding, and past it: the sub-step must cross the surface
                if hi - lo < 1e-15:
                    break
            if hi < best:
                best = hi
        return best

    @numba.njit
    def advance(y, dt, steps, alpha):
        """``steps`` steps of length ``dt`` from the extended state y (2n+1), in place."""
        work = np.empty((work_rows, dim + 1))
        y_next = np.empty(dim + 1)
        trial = np.empty(dim + 1)
        s0 = np.empty(n_switch)
        s1 = np.empty(n_switch)
        s_trial = np.empty(n_switch)
        frozen = np.zeros(n_control, dtype=np.bool_)
        if alpha >= 1.0:
            frozen[:] = bang_bang
        holds = False
        for i in range(n_control):
            holds = holds or frozen[i]
        u_before = np.zeros(n_control)
        switching(y[:dim], alpha, s0)  # then carried from each step's end, where it was just evaluated
        for _ in range(steps):
            remaining = dt
            done = False
            for _split in range(8):
                if _split > 0:
                    switching(y[:dim], alpha, s0)
                if holds:
                    control_law(y[:dim], alpha, u_before)  # the current arc's bang-bang values
                step(y, remaining, alpha, y_next, work, frozen, u_before)
                switching(y_next[:dim], alpha, s1)
                crossed = False
                for j in range(n_switch):
                    if (s0[j] < 0.0) != (s1[j] < 0.0) and s0[j] != 0.0:
                        crossed = True
                if not crossed:
                    done = True
                    break
                frac = first_crossing(y, remaining, alpha, s0, s1, work, trial, s_trial, frozen, u_before)
                if frac >= 1.0 - 1e-12:  # the root ends the step: take it on the old arc
                    step(y, remaining, alpha, y_next, work, frozen, u_before)
                    done = True
                    break
                # sub-step to just past the root (regula falsi keeps that end), then the rest of the step
                step(y, frac * remaining, alpha, y_next, work, frozen, u_before)
                y[:] = y_next
                remaining = remaining * (1.0 - frac)
            if not done:
                if holds:
                    control_law(y[:dim], alpha, u_before)
                step(y, remaining, alpha, y_next, work, frozen, u_before)
                switching(y_next[:dim], alpha, s1)
            y[:] = y_next
            s0[:] = s1

    @numba.njit
    def extend(y0):
        y = np.zeros(dim + 1)
        y[:dim] = y0[:dim]
        return y

    @numba.njit
    def propagate(y0, duration, steps, alpha):
        y = extend(y0)
        advance(y, duration / steps, steps, alpha)
        return y

    @numba.njit
    def propagate_batch(y0s, durations, steps, alpha):
        out = np.empty((y0s.shape[0], dim + 1))
        for b in range(y0s.shape[0]):
            y = extend(y0s[b])
            advance(y, durations[b] / steps, steps, alpha)
            out[b] = y
        return out

    @numba.njit
    def sample(y0, duration, steps, alpha, every):
        dt = duration / steps
        rows = steps // every + 1
        grid = np.empty((rows, dim + 1))
        y = extend(y0)
        grid[0] = y
        for row in range(1, rows):
            advance(y, dt, every, alpha)
            grid[row] = y
        return grid

    @numba.njit
    def hamiltonian(y, alpha):
        u = np.empty(n_control)
        control_law(y[:dim], alpha, u)
        return hamiltonian_of(y[:dim], u, alpha)

    @numba.njit
    def control(y, alpha):
        u = np.empty(n_control)
        control_law(y[:dim], alpha, u)
        return u

    @numba.njit
    def switching_values(y, alpha):
        out = np.empty(n_switch)
        switching(y[:dim], alpha, out)
        return out

    return Kernels(propagate=propagate, propagate_batch=propagate_batch, sample=sample,
                   hamiltonian=hamiltonian, control=control, switching=switching_values)
