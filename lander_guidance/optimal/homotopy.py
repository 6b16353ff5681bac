"""Continuation in α: from the quadratic extremal (α = 0) to the time- or mass-optimal one.

The path is followed in s = -log10(1 - α), so that equal steps in s are geometric in 1 - α: near the
bang-bang limit the extremal changes on the scale of 1 - α itself (ERRATA.md), and a step uniform in α
would either crawl or jump. The step adapts (grows after a converged solve, shrinks after a failed
one, and the path gives up below ``min_step``). Each solve starts from a secant prediction through the
last two extremals. When the target is α = 1 exactly, the path stops at 1 - α = ``final_gap`` and a
last solve at α = 1 follows, with the bang-bang law and its switching times located by the
integrator (``kernels``).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from lander_guidance.optimal.shooting import MultipleShooting, ShootingConfig, ShootingGuess
from lander_guidance.optimal.solution import OptimalSolution
from lander_sim.problems import Problem


@dataclass(frozen=True, kw_only=True)
class HomotopySettings:
    """Step control of the continuation, in s = -log10(1 - α)."""

    initial_step: float = 0.5
    min_step: float = 1e-3
    max_step: float = 2.0
    growth: float = 1.5
    shrink: float = 0.4
    final_gap: float = 1e-8  # 1 - α of the last regularised extremal before α = 1 exactly
    try_target_below: float = 1e-2  # once 1 - α is this small, try α = 1 after every converged step
    max_solves: int = 120
    jump_lengths: tuple[float, ...] = (math.inf, 2.0, 1.0, 0.5)  # tried in s after a stall (inf: the target)
    max_jumps: int = 3

    def __post_init__(self) -> None:
        if not 0.0 < self.min_step <= self.initial_step <= self.max_step:
            raise ValueError('need 0 < min_step <= initial_step <= max_step')
        if not (0.0 < self.shrink < 1.0 < self.growth):
            raise ValueError('need 0 < shrink < 1 < growth')
        if not 0.0 < self.final_gap < 1.0:
            raise ValueError('final_gap must lie in (0, 1)')


def alpha_to_s(alpha: float) -> float:
    return math.inf if alpha >= 1.0 else -math.log10(1.0 - alpha)


def s_to_alpha(s: float) -> float:
    return 1.0 - 10.0 ** (-s)


@dataclass(kw_only=True)
class HomotopyResult:
    """The extremal at the target α (``solution``, None when the path gave up) and the path walked."""

    solution: OptimalSolution | None
    path: list[tuple[float, bool]] = field(default_factory=list)  # (α, converged) per solve
    message: str = ''
    elapsed_s: float = 0.0

    @property
    def solves(self) -> int:
        return len(self.path)


def _jump(attempt, history, *, s_now: float, s_end: float, alpha_target: float,
          lengths: tuple[float, ...]) -> tuple[float, OptimalSolution] | None:
    """Solves at s_now + each of ``lengths`` (capped at the target) from the last extremal; the first
    that converges, as (s, solution)."""
    _, final_time, nodes = history[-1]
    tried = set()
    for length in lengths:
        s_try = min(s_now + length, s_end)
        at_target = s_try >= s_end
        alpha = alpha_target if at_target else s_to_alpha(s_try)
        if alpha in tried:
            continue
        tried.add(alpha)
        solution = attempt(alpha, ShootingGuess(final_time=final_time, nodes=nodes))
        if solution.converged:
            return (alpha_to_s(alpha) if not at_target else s_end), solution
    return None


def continue_to(*, problem: Problem, start: OptimalSolution, alpha_target: float | None = None,
                config: ShootingConfig | None = None,
                settings: HomotopySettings | None = None) -> HomotopyResult:
    """Follow the extremals of ``problem`` from ``start`` (an extremal at start.alpha, same initial
    state) to ``alpha_target`` (default ``problem.alpha``)."""
    settings = settings or HomotopySettings()
    alpha_target = problem.alpha if alpha_target is None else float(alpha_target)
    started = time.perf_counter()
    x0 = start.initial_state
    time_scale = problem.model.time_scale_s
    s_end = min(alpha_to_s(alpha_target), -math.log10(settings.final_gap))
    s_now = alpha_to_s(start.alpha)
    if not start.converged or not s_now <= s_end:
        return HomotopyResult(solution=None, message='start is not a converged extremal before the target')

    def unknowns(solution: OptimalSolution) -> tuple[float, np.ndarray]:
        return solution.final_time / time_scale, solution.nodes

    history = [(s_now, *unknowns(start))]
    step = settings.initial_step
    jumps = 0
    result = HomotopyResult(solution=None)
    current = start

    def attempt(alpha: float, guess: ShootingGuess) -> OptimalSolution:
        shooting = MultipleShooting(problem=problem, config=config, alpha=alpha)
        solution = shooting.solve(initial_state=x0, guess=guess)
        result.path.append((alpha, solution.converged))
        return solution

    while s_now < s_end:
        if result.solves >= settings.max_solves:
            result.message = f'gave up: {settings.max_solves} solves'
            break
        s_next = min(s_now + step, s_end)
        if len(history) >= 2:  # secant predictor through the last two extremals
            (s_a, tf_a, nodes_a), (s_b, tf_b, nodes_b) = history[-2], history[-1]
            w = (s_next - s_b) / (s_b - s_a)
            guess = ShootingGuess(final_time=tf_b + w * (tf_b - tf_a), nodes=nodes_b + w * (nodes_b - nodes_a))
            if not guess.final_time > 0.0:
                guess = ShootingGuess(final_time=tf_b, nodes=nodes_b)
        else:
            guess = ShootingGuess(final_time=history[-1][1], nodes=history[-1][2])
        last = s_next >= s_end and alpha_target < 1.0
        solution = attempt(alpha_target if last else s_to_alpha(s_next), guess)
        if solution.converged:
            current, s_now = solution, s_next
            history.append((s_now, *unknowns(solution)))
            step = min(step * settings.growth, settings.max_step)
            if alpha_target >= 1.0 and 1.0 - current.alpha <= settings.try_target_below:
                final = attempt(1.0, ShootingGuess(final_time=history[-1][1], nodes=history[-1][2]))
                if final.converged:  # the bang-bang extremal, reached early
                    current = final
                    break
        else:
            step *= settings.shrink
            if step < settings.min_step:
                # a stall: the branch may turn back (a fold in α); jump over it from the last extremal
                jumped = _jump(attempt, history, s_now=s_now, s_end=s_end, alpha_target=alpha_target,
                               lengths=settings.jump_lengths)
                if jumped is None or jumps >= settings.max_jumps:
                    result.message = (f'gave up at alpha = {s_to_alpha(s_now):.10g}: step below '
                                      f'{settings.min_step}')
                    break
                jumps += 1
                s_now, current = jumped
                if current.alpha >= alpha_target:
                    break
                history.append((s_now, *unknowns(current)))
                step = settings.initial_step
    else:
        if alpha_target >= 1.0:  # the bang-bang extremal itself
            final = attempt(1.0, ShootingGuess(final_time=history[-1][1], nodes=history[-1][2]))
            if final.converged:
                current = final
            else:
                result.message = f'no convergence at alpha = 1 from 1 - alpha = {settings.final_gap:g}'
    if current.converged and current.alpha == alpha_target:
        result.solution = current
        result.message = 'reached the target'
    result.elapsed_s = time.perf_counter() - started
    return result
