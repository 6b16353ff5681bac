"""Online re-solving (MPC): the project's own indirect solver re-run from the current state at a fixed period.

At every ``replan_period_s`` of its clock the policy solves the optimal landing from the state it is shown, warm
from its last extremal (``IndirectSolver.solve(previous=...)``, no cold fallback: a re-plan must be quick), and
flies that extremal's control open-loop until the next re-plan (the control samples of the solution, linearly
interpolated in time). A failed re-plan keeps the plan it has; within ``min_replan_time_s`` of the plan's end it
stops re-planning; after the plan's end, and until a first plan is found, it holds the model's hover control
(``control_guess``). The cost of the rate is the solve time of each
re-plan (``solve_times_s``); what it buys is the feedback.
"""
from __future__ import annotations

import time

import numpy as np

from lander_guidance.optimal.solution import OptimalSolution
from lander_guidance.optimal.solve import IndirectSolver
from lander_sim.problems import Problem

# re-planning periods [s] per model: ~10 plans per landing (QUAD 1.4-3.6 s, the landers 20-100 s)
REPLAN_PERIOD_S = {'quad': 0.25, 'ssc': 5.0, 'rwsc': 5.0, 'tvr': 5.0}


class MpcGuidance:
    """The re-planning policy: SI state -> control, one call per control period of ``control_rate_hz``.

    :param problem: the landing problem.
    :param initial_solution: an accepted extremal from the first state, if one is at hand (else solved at tick 0,
        with the solver's every fallback).
    :param replan_period_s: the re-planning period [s] (default ``REPLAN_PERIOD_S`` of the model).
    :param min_replan_time_s: no re-plan within this [s] of the plan's end (default two periods).
    """

    def __init__(self, *, problem: Problem, control_rate_hz: float = 100.0, replan_period_s: float | None = None,
                 initial_solution: OptimalSolution | None = None, min_replan_time_s: float | None = None) -> None:
        self.solver = IndirectSolver(problem=problem)
        period = replan_period_s or REPLAN_PERIOD_S[problem.model.name]
        self.replan_ticks = max(1, int(round(period * control_rate_hz)))
        self.min_replan_time_s = 2.0 * period if min_replan_time_s is None else min_replan_time_s
        self.period = 1.0 / control_rate_hz
        hover = problem.model.control_guess or tuple(0.0 for _ in problem.model.control_names)
        self.hold = problem.model.clip_control(np.asarray(hover, dtype=float))
        self.plan = initial_solution if initial_solution is not None and initial_solution.converged else None
        self.plan_start_tick = 0
        self.tick = 0
        self.solve_times_s: list[float] = []
        self.failed_replans = 0

    def _replan(self, x: np.ndarray) -> None:
        start = time.perf_counter()
        if self.plan is None:
            solution = self.solver.solve(initial_state=x)
        else:
            solution = self.solver.solve(initial_state=x, previous=self.plan, fallback=False)
        self.solve_times_s.append(time.perf_counter() - start)
        if self.solver.criteria.rejects(solution) is None:
            self.plan, self.plan_start_tick = solution, self.tick
        else:
            self.failed_replans += 1

    def __call__(self, state: np.ndarray) -> np.ndarray:
        x = np.asarray(state, dtype=float)
        elapsed = (self.tick - self.plan_start_tick) * self.period
        remaining = self.plan.final_time - elapsed if self.plan is not None else np.inf
        due = self.tick % self.replan_ticks == 0 and not (self.tick == 0 and self.plan is not None)
        if self.plan is None or (due and remaining > self.min_replan_time_s):
            self._replan(x)
            elapsed = (self.tick - self.plan_start_tick) * self.period
        self.tick += 1
        if self.plan is None:
            return self.hold.copy()
        times, controls = self.plan.times, self.plan.controls
        if elapsed >= self.plan.final_time:
            return self.hold.copy()
        return np.array([np.interp(elapsed, times, controls[:, j]) for j in range(controls.shape[1])])
