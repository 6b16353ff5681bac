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

A problem with a ``regularised_alpha`` (QUAD-TOC: time-optimal, u2 with singular arcs) re-plans warm over the
plan's arcs alone (no cold arc solve: a direct solve on 300 intervals, which near the end found nothing
either). The tail of a plan cut inside a singular arc starts on the singular surface, a structure the arc shooting
cannot shoot (a bang arc led onto it does not converge). There, and wherever the time-optimal re-plan fails,
MPC re-plans the regularised problem (α = ``regularised_alpha``, smooth u2; the multiple shooting warm from the
plan's tail, then cold) and flies that plan, whose extremal lands 0.45-1.64 % later than the time optimum from
the same state. A plan of the regularised problem is re-planned the same way: it has no arcs to warm the arc
shooting from.

Such plans are bang-bang in both controls, and a switch held from the start of a control period is up to a
period (10 ms) early or late; at the thrust limit that leaves the states from which the plan's target is
reachable in its time. For them the plan's control is held at its mean over each control period (``hold``
'mean'; elsewhere the default stays the sample at the period's start, 'sample'), along the dense trajectory,
singular arcs included. Each re-plan's kind is counted (``replan_kinds``: ``PLAN_KINDS`` or 'failed') and logged
with the reason the problem's own re-plan gave where it fell back (``replan_log``).
"""
from __future__ import annotations

import logging
import time
from dataclasses import replace

import numpy as np

from lander_guidance.baselines.zem_zev import ZemZevPolicy
from lander_guidance.optimal.solution import OptimalSolution, tail_solution
from lander_guidance.optimal.solve import IndirectSolver, regularised_problem
from lander_sim.problems import Problem

# re-planning periods [s] per model: ~10 plans per landing (QUAD 1.4-3.6 s, the landers 20-100 s)
REPLAN_PERIOD_S = {'quad': 0.25, 'ssc': 5.0, 'rwsc': 5.0, 'tvr': 5.0}
SHORTEST_TAIL = 0.02  # a tail guess keeps at least this fraction of the plan's t_f
# what a re-plan that succeeded flew: the problem's own extremal warm or cold, or (a problem with a
# ``regularised_alpha``) the regularised problem's, warm or cold
PLAN_KINDS = ('warm', 'cold', 'regularised warm', 'regularised cold')
# how the plan's control is held over a control period: its value at the period's start ('sample'), or its mean
# over the period along the extremal's dense trajectory ('mean', arcs included)
HOLDS = ('sample', 'mean')

log = logging.getLogger(__name__)


class MpcGuidance:
    """The re-planning policy: SI state -> control, one call per control period of ``control_rate_hz``.

    :param problem: the landing problem.
    :param initial_solution: an accepted extremal from the first state, if one is at hand (else solved at tick 0,
        with the solver's every fallback).
    :param replan_period_s: the re-planning period [s] (default ``REPLAN_PERIOD_S`` of the model).
    :param min_replan_time_s: no re-plan within this [s] of the plan's end (default two periods).
    :param hold: ``HOLDS``: the plan's control at each period's start, or its mean over the period (default: the
        mean where the problem has a ``regularised_alpha``, time-optimal QUAD-TOC, else the sample).
    """

    def __init__(self, *, problem: Problem, control_rate_hz: float = 100.0, replan_period_s: float | None = None,
                 initial_solution: OptimalSolution | None = None, min_replan_time_s: float | None = None,
                 hold: str | None = None) -> None:
        hold = hold or ('mean' if problem.regularised_alpha is not None else 'sample')
        if hold not in HOLDS:
            raise ValueError(f'unknown control hold {hold!r}; known: {", ".join(HOLDS)}')
        self.hold = hold
        self.problem = problem
        self.solver = IndirectSolver(problem=problem)
        # the regularised problem's solver (None: the problem has none)
        self.regularised = (IndirectSolver(problem=regularised_problem(problem=problem))
                            if problem.regularised_alpha is not None else None)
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
        self.replan_kinds = dict.fromkeys((*PLAN_KINDS, 'failed'), 0)  # re-plans by what they flew
        # (tick, kind, why the problem's own re-plan failed or None) of each re-plan
        self.replan_log: list[tuple[int, str, str | None]] = []
        self.falling_back = self.plan is None  # flying the fallback law (no plan, or the last re-plan failed)
        self.fallback_ticks = 0

    def _solver_of(self, plan: OptimalSolution) -> IndirectSolver:
        """The solver whose problem ``plan`` solves: the regularised one for a plan at its α."""
        if self.regularised is not None and not plan.arcs and plan.alpha == self.regularised.problem.alpha:
            return self.regularised
        return self.solver

    def _adopt(self, plan: OptimalSolution) -> None:
        """Fly ``plan`` from now: its dense trajectory and the control along it."""
        solver = self._solver_of(plan)
        self.plan = plan
        self._dense = solver.dense_trajectory(plan)
        times = self._dense[0]
        if plan.arcs and self.hold == 'sample':  # its uniform control samples
            times, controls = plan.times, plan.controls
        else:  # each arc's own control (a singular arc's law) along the dense trajectory, or u*(x, λ) along it
            controls = solver.dense_controls(plan, self._dense)
        self._schedule = (times, controls)
        # ∫_0^t u dt along the schedule (trapezoids), for the mean of the plan's control over a control period
        steps = 0.5 * (controls[1:] + controls[:-1]) * np.diff(times)[:, None]
        self._integral = np.vstack((np.zeros((1, controls.shape[1])), np.cumsum(steps, axis=0)))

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

    def _solve(self, x: np.ndarray) -> tuple[OptimalSolution, str, str | None]:
        """(solution, its kind, why the problem's own re-plan failed where the regularised one was tried)."""
        if self.plan is None:
            solution = self.solver.solve(initial_state=x)
            if self.regularised is not None and self.solver.last_path == 'regularised':
                why = solution.message
                if self.solver.last_stand_in_accepted:  # the regularised extremal, accepted at its own α
                    solution = replace(solution, converged=True)
                return solution, 'regularised cold', why
            return solution, 'cold', None
        previous = self._warm_start()
        if self.regularised is None:
            solution = self.solver.solve(initial_state=x, previous=previous, homotopy=False)
            kind = 'warm' if self.solver.last_path == 'warm' else 'cold'
            self.cold_replans += kind == 'cold'
            return solution, kind, None
        why = 'the plan is the regularised extremal'
        if self._solver_of(self.plan) is self.solver:
            solution = self.solver.solve(initial_state=x, previous=previous, fallback=False)
            why = self.solver.criteria.rejects(solution)
            if why is None:
                return solution, 'warm', None
        solution = self.regularised.solve(initial_state=x, previous=previous, homotopy=False)
        if self.regularised.last_path != 'warm':
            self.cold_replans += 1
        return solution, f'regularised {self.regularised.last_path}', why

    def _replan(self, x: np.ndarray) -> None:
        start = time.perf_counter()
        kind, why = 'failed', None
        try:
            solution, kind, why = self._solve(x)
            reason = self._solver_of(solution).criteria.rejects(solution)
        except Exception as error:  # noqa: BLE001 (a failed re-plan must never end the flight)
            reason = f'{type(error).__name__}: {error}'
        self.solve_times_s.append(time.perf_counter() - start)
        if reason is None:
            self._adopt(solution)
            self.plan_start_tick, self.falling_back = self.tick, False
        else:
            kind = 'failed'
            self.failed_replans += 1
            self.falling_back = True
            log.warning('%s: re-plan at tick %d failed (%s); flying ZEM/ZEV until one succeeds',
                        self.problem.name, self.tick, reason)
            why = reason if why is None else f'{why}; then {reason}'
        self.replan_kinds[kind] = self.replan_kinds.get(kind, 0) + 1
        self.replan_log.append((self.tick, kind, why))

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
        if self.hold == 'mean':
            end = min(elapsed + self.period, float(times[-1]))
            if end > elapsed:
                integral = self._integral
                return np.array([(np.interp(end, times, integral[:, j]) - np.interp(elapsed, times, integral[:, j]))
                                 / (end - elapsed) for j in range(controls.shape[1])])
        return np.array([np.interp(elapsed, times, controls[:, j]) for j in range(controls.shape[1])])
