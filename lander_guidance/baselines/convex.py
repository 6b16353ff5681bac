"""Fuel-optimal SSC landing by lossless convexification (Açıkmeşe & Ploen 2007): a second-order cone program.

In the thrust acceleration a = T/m [m/s²], its slack σ ≥ |a| and z = ln m [ln kg] the landing is

    r̈ = a + g,  ż = -σ / c2,  |a| ≤ σ ≤ ρ e^(-z)   (ρ = c1, the maximum thrust [N]; no minimum: SSC's u1 ≥ 0),

minimise the propellant, i.e. maximise z(t_f), with r(t_f) = v(t_f) = 0. The relaxation |a| ≤ σ is lossless: at
the optimum |a| = σ. The bound σ ≤ ρ e^(-z) is replaced by its tangent at a reference z_ref(t),
σ ≤ ρ e^(-z_ref) (1 - (z - z_ref)), which lies below it (e^(-z) is convex): first z_ref = ln(m0 - c1 t / c2), the
mass of a full burn, then the solution's own z, ``relinearisations`` times, so that the tangent is taken where the
solution flies. The control is piecewise constant on ``intervals`` equal intervals (exact discretisation of the
double integrator). The final time is free: a coarse scan of t_f, then a golden-section search on the best bracket.

``ConvexGuidance`` flies it: the plan is re-solved from the current state every ``replan_period_s`` and held in
between (the thrust acceleration of the current interval, as a thrust fraction at the current mass).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lander_guidance.baselines.zem_zev import time_to_go
from lander_sim.models.moon import C1_N, C2_M_S, GRAVITY_M_S2
from lander_sim.problems import Problem

GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True, kw_only=True)
class ConvexPlan:
    """A solved landing: ``final_time`` [s], ``times`` (N+1,) [s], ``acceleration`` (N, 2) thrust accelerations
    [m/s²] held on each interval, ``mass`` (N+1,) [kg] and the propellant ``fuel_kg``; ``slack_gap`` the largest
    σ - |a| [m/s²] (0 when the relaxation is lossless)."""

    final_time: float
    times: np.ndarray
    acceleration: np.ndarray
    mass: np.ndarray
    fuel_kg: float
    slack_gap: float


class ConvexLanding:
    """The SOCP of the module docstring, built once with cvxpy (parameters: initial state, interval length and
    the tangent of the thrust bound) and solved by Clarabel.

    :param problem: SSC-MOC (a mass state and a thrust direction steered freely); ValueError otherwise.
    :param intervals: equal control intervals.
    :param relinearisations: solves with the tangent at the previous solution's z, after the first.
    """

    def __init__(self, *, problem: Problem, intervals: int = 60, relinearisations: int = 2) -> None:
        import cvxpy as cp

        if problem.model.name != 'ssc':
            raise ValueError(f'convex guidance is written for the ssc model, not {problem.model.name}')
        self.problem = problem
        self.intervals = intervals
        self.relinearisations = relinearisations
        n = intervals
        self._cp = cp
        self.x0 = cp.Parameter(4)  # r0, v0 [m, m/s]
        self.z0 = cp.Parameter()  # ln m0
        self.dt = cp.Parameter(nonneg=True)
        self.half_dt2 = cp.Parameter(nonneg=True)
        self.tangent_value = cp.Parameter(n, nonneg=True)  # ρ e^(-z_ref) (1 + z_ref)
        self.tangent_slope = cp.Parameter(n, nonneg=True)  # ρ e^(-z_ref)
        self.r = cp.Variable((n + 1, 2))
        self.v = cp.Variable((n + 1, 2))
        self.z = cp.Variable(n + 1)
        self.a = cp.Variable((n, 2))
        self.sigma = cp.Variable(n)
        g = np.array([0.0, -GRAVITY_M_S2])
        constraints = [self.r[0] == self.x0[0:2], self.v[0] == self.x0[2:4], self.z[0] == self.z0,
                       self.r[n] == 0.0, self.v[n] == 0.0,
                       cp.norm(self.a, 2, axis=1) <= self.sigma,
                       self.sigma <= self.tangent_value - cp.multiply(self.tangent_slope, self.z[:n])]
        for k in range(n):
            acceleration = self.a[k] + g
            constraints += [self.r[k + 1] == self.r[k] + self.dt * self.v[k] + self.half_dt2 * acceleration,
                            self.v[k + 1] == self.v[k] + self.dt * acceleration]
        constraints.append(self.z[1:] == self.z[:n] - (self.dt / C2_M_S) * self.sigma)
        self.program = cp.Problem(cp.Minimize(cp.sum(self.sigma)), constraints)

    def _tangent(self, z_ref: np.ndarray) -> None:
        slope = C1_N * np.exp(-z_ref)
        self.tangent_slope.value = slope
        self.tangent_value.value = slope * (1.0 + z_ref)

    def solve_fixed_time(self, *, initial_state: np.ndarray, final_time: float) -> ConvexPlan | None:
        """The plan with t_f = ``final_time`` [s] from the SI state (x, z, vx, vz, m); None when infeasible."""
        x = np.asarray(initial_state, dtype=float)
        n = self.intervals
        dt = final_time / n
        times = np.linspace(0.0, final_time, n + 1)
        full_burn = x[4] - C1_N / C2_M_S * times[:n]
        if full_burn[-1] <= 0.0:
            return None
        self.x0.value, self.z0.value = x[:4], math.log(x[4])
        self.dt.value, self.half_dt2.value = dt, 0.5 * dt * dt
        z_ref = np.log(full_burn)
        for _ in range(1 + self.relinearisations):
            self._tangent(z_ref)
            try:
                self.program.solve(solver='CLARABEL')
            except self._cp.error.SolverError:
                return None
            if self.program.status not in ('optimal', 'optimal_inaccurate'):
                return None
            z_ref = np.asarray(self.z.value)[:n]
        a = np.asarray(self.a.value)
        mass = np.exp(np.asarray(self.z.value))
        gap = float(np.max(np.asarray(self.sigma.value) - np.linalg.norm(a, axis=1)))
        return ConvexPlan(final_time=final_time, times=times, acceleration=a, mass=mass,
                          fuel_kg=float(mass[0] - mass[-1]), slack_gap=gap)

    def solve(self, *, initial_state: np.ndarray, final_time_bounds: tuple[float, float] | None = None,
              scan: int = 8, tolerance_s: float = 0.05) -> ConvexPlan | None:
        """The fuel-optimal plan over t_f in ``final_time_bounds`` [s] (default 0.3-2 × the ZEM/ZEV time to go):
        ``scan`` values, then golden sections to ``tolerance_s``. None when no t_f is feasible."""
        x = np.asarray(initial_state, dtype=float)
        if final_time_bounds is None:
            t_go = max(time_to_go(r=x[0:2], v=x[2:4], gravity=GRAVITY_M_S2), 1.0)
            final_time_bounds = (0.3 * t_go, 2.0 * t_go)
        cache: dict[float, ConvexPlan | None] = {}

        def fuel(t: float) -> float:
            if t not in cache:
                cache[t] = self.solve_fixed_time(initial_state=x, final_time=t)
            return math.inf if cache[t] is None else cache[t].fuel_kg

        grid = np.linspace(*final_time_bounds, scan)
        values = [fuel(float(t)) for t in grid]
        best = int(np.argmin(values))
        if not math.isfinite(values[best]):
            return None
        lo, hi = float(grid[max(best - 1, 0)]), float(grid[min(best + 1, scan - 1)])
        c, d = hi - GOLDEN * (hi - lo), lo + GOLDEN * (hi - lo)
        while hi - lo > tolerance_s:
            if fuel(c) <= fuel(d):
                hi, d = d, c
                c = hi - GOLDEN * (hi - lo)
            else:
                lo, c = c, d
                d = lo + GOLDEN * (hi - lo)
        feasible = [plan for plan in cache.values() if plan is not None]
        return min(feasible, key=lambda plan: plan.fuel_kg)


class ConvexGuidance:
    """The convex plan flown as a policy: SI state -> control, re-planned every ``replan_period_s`` [s] of its own
    clock (one call per control period of ``control_rate_hz``), the plan held in between; after the plan's end,
    or when no plan is found, the hover thrust upright. One instance per landing (it keeps the plan)."""

    def __init__(self, *, problem: Problem, control_rate_hz: float = 100.0, replan_period_s: float = 2.0,
                 intervals: int = 40, min_replan_time_s: float = 3.0) -> None:
        self.landing = ConvexLanding(problem=problem, intervals=intervals)
        self.period = 1.0 / control_rate_hz
        self.replan_ticks = max(1, int(round(replan_period_s * control_rate_hz)))
        self.min_replan_time_s = min_replan_time_s
        self.lower = np.asarray(problem.model.control_lower, dtype=float)
        self.upper = np.asarray(problem.model.control_upper, dtype=float)
        self.tick = 0
        self.plan: ConvexPlan | None = None
        self.plan_start_tick = 0

    def __call__(self, state: np.ndarray) -> np.ndarray:
        x = np.asarray(state, dtype=float)
        elapsed = (self.tick - self.plan_start_tick) * self.period
        remaining = self.plan.final_time - elapsed if self.plan is not None else math.inf
        if self.tick % self.replan_ticks == 0 and remaining > self.min_replan_time_s:
            bounds = None if self.plan is None else (max(0.5 * remaining, 0.5), 1.5 * remaining)
            plan = self.landing.solve(initial_state=x, final_time_bounds=bounds, scan=5)
            if plan is not None:
                self.plan, self.plan_start_tick, elapsed = plan, self.tick, 0.0
        self.tick += 1
        if self.plan is None or elapsed >= self.plan.final_time:
            a = np.array([0.0, GRAVITY_M_S2])
        else:
            k = min(int(elapsed / self.plan.final_time * self.landing.intervals), self.landing.intervals - 1)
            a = self.plan.acceleration[k]
        u = np.array([float(np.hypot(a[0], a[1])) * x[4] / C1_N, math.atan2(a[0], a[1])])
        return np.clip(u, self.lower, self.upper)
