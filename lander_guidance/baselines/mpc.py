"""Online re-solving (MPC): the project's own indirect solver re-run from the current state at a fixed period.

At every ``replan_period_s`` of its clock the policy solves the optimal landing from the state it is shown, warm
from the tail of its plan at the time flown (by Bellman's principle the optimal landing from the plan's own point
there; ``solution.tail_solution``), then, should that fail, cold (the solver's direct-transcription guess, no
continuation in α), and flies that extremal's control open-loop until the next re-plan: u*(x, λ) of the minimum
principle along the extremal's own integration grid (``dense_trajectory``, ``dense_controls``), linearly
interpolated in time; on an extremal with singular arcs, its uniform control samples. (Its uniform samples alone,
100 per landing, smeared the landers' coast-to-burn switch over a quarter to half a second: the vehicle then
left the plan where the landing from there is longest, and re-planned into a longer landing.) Within ``min_replan_time_s`` of the plan's end it stops re-planning.

A re-plan that fails both ways or raises is counted (``failed_replans``), logged (warning, ``logging``) and never
ends the flight: from then until a re-plan succeeds, and after the plan's end, the policy flies ZEM/ZEV feedback
(``zem_zev.ZemZevPolicy``), which lands from wherever it takes over, rather than an open-loop plan that no longer
starts where the vehicle is. Until a first plan is found it flies ZEM/ZEV as well. The cost of the rate is the
solve time of each re-plan (``solve_times_s``); what it buys is the feedback.
"""
from __future__ import annotations

import logging
import time

import numpy as np

from lander_guidance.baselines.zem_zev import ZemZevPolicy
from lander_guidance.optimal.solution import OptimalSolution, tail_solution
from lander_guidance.optimal.solve import IndirectSolver
from lander_sim.problems import Problem

# re-planning periods [s] per model: ~10 plans per landing (QUAD 1.4-3.6 s, the landers 20-100 s)
REPLAN_PERIOD_S = {'quad': 0.25, 'ssc': 5.0, 'rwsc': 5.0, 'tvr': 5.0}
SHORTEST_TAIL = 0.02  # a tail guess keeps at least this fraction of the plan's t_f

log = logging.getLogger(__name__)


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
        self.problem = problem
        self.solver = IndirectSolver(problem=problem)
        period = replan_period_s or REPLAN_PERIOD_S[problem.model.name]
        self.replan_ticks = max(1, int(round(period * control_rate_hz)))
        self.min_replan_time_s = 2.0 * period if min_replan_time_s is None else min_replan_time_s
        self.period = 1.0 / control_rate_hz
        self.fallback = ZemZevPolicy(problem=problem)
        self.plan: OptimalSolution | None = None
        self._dense: tuple | None = None  # the plan's dense trajectory
        self._schedule: tuple[np.ndarray, np.ndarray] | None = None  # the plan's control: times [s], controls
        if initial_solution is not None and initial_solution.converged:
            self._adopt(initial_solution)
        self.plan_start_tick = 0
        self.tick = 0
        self.solve_times_s: list[float] = []
        self.failed_replans = 0
        self.cold_replans = 0  # re-plans whose warm start failed and a cold start was tried
        self.falling_back = self.plan is None  # flying the fallback law (no plan, or the last re-plan failed)
        self.fallback_ticks = 0

    def _adopt(self, plan: OptimalSolution) -> None:
        """Fly ``plan`` from now: its dense trajectory and the control along it."""
        self.plan = plan
        self._dense = self.solver.dense_trajectory(plan)
        if plan.arcs:
            self._schedule = (plan.times, plan.controls)
        else:
            self._schedule = (self._dense[0], self.solver.shooting.dense_controls(self._dense[1]))

    def _warm_start(self) -> OptimalSolution:
        """The plan's tail from the time flown on it (the plan itself at its start)."""
        elapsed = (self.tick - self.plan_start_tick) * self.period
        if elapsed <= 0.0:
            return self.plan
        dense = self._dense
        times = dense[0]
        last = int(np.searchsorted(times, (1.0 - SHORTEST_TAIL) * self.plan.final_time, side='right')) - 1
        index = min(int(np.searchsorted(times, elapsed)), max(last, 0))
        return tail_solution(problem=self.problem, solution=self.plan, dense=dense, index=index)

    def _replan(self, x: np.ndarray) -> None:
        start = time.perf_counter()
        try:
            if self.plan is None:
                solution = self.solver.solve(initial_state=x)
            else:
                solution = self.solver.solve(initial_state=x, previous=self._warm_start(), homotopy=False)
                if self.solver.last_path != 'warm':
                    self.cold_replans += 1
            reason = self.solver.criteria.rejects(solution)
        except Exception as error:  # noqa: BLE001 (a failed re-plan must never end the flight)
            reason = f'{type(error).__name__}: {error}'
        self.solve_times_s.append(time.perf_counter() - start)
        if reason is None:
            self._adopt(solution)
            self.plan_start_tick, self.falling_back = self.tick, False
        else:
            self.failed_replans += 1
            self.falling_back = True
            log.warning('%s: re-plan at tick %d failed (%s); flying ZEM/ZEV until one succeeds',
                        self.problem.name, self.tick, reason)

    def __call__(self, state: np.ndarray) -> np.ndarray:
        x = np.asarray(state, dtype=float)
        elapsed = (self.tick - self.plan_start_tick) * self.period
        remaining = self.plan.final_time - elapsed if self.plan is not None else np.inf
        due = self.tick % self.replan_ticks == 0 and not (self.tick == 0 and self.plan is not None)
        if (self.plan is None and self.tick == 0) or (due and remaining > self.min_replan_time_s):
            self._replan(x)
            elapsed = (self.tick - self.plan_start_tick) * self.period
        self.tick += 1
        if self.plan is None or self.falling_back or elapsed >= self.plan.final_time:
            self.fallback_ticks += 1
            return self.fallback(x)
        times, controls = self._schedule
        return np.array([np.interp(elapsed, times, controls[:, j]) for j in range(controls.shape[1])])
