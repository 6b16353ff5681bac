"""Random walks of optimal trajectories (paper, data generation; symmetric step per ERRATA.md).

A walk starts at a state drawn uniformly in the problem's walk-start area (A itself, or for TVR a
vertical descent), solved cold; each next initial state is the
previous one plus δ_i ~ U(-η r_i, η r_i) per variable (r_i the range of A), solved warm from the
previous solution. A walk ends when it leaves A or after ``max_length`` trajectories. Every stored
trajectory passed the solver's acceptance criteria; a rejected solve ends the walk and is counted.
A failed warm step is retried as ``WalkSettings.rescue`` says: cold then by continuation in α
(``'cold-and-homotopy'``), cold only (``'cold'``), or not at all (``'none'``); where the failures are
states that no start solves, each retry costs seconds and rescues nothing (``bench/walk_rescue.py``).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from lander_guidance.optimal.solution import OptimalSolution
from lander_guidance.optimal.solve import IndirectSolver


RESCUES = ('cold-and-homotopy', 'cold', 'none')


@dataclass(frozen=True, kw_only=True)
class WalkSettings:
    eta: float = 0.02
    max_length: int = 300
    start_attempts: int = 10
    rescue: str = 'cold-and-homotopy'  # how a failed warm step is retried before the walk ends: RESCUES
    area_level: int = 0  # walks start and stay in A_level (Problem.extended_area); 0: the area A itself

    def __post_init__(self) -> None:
        if self.rescue not in RESCUES:
            raise ValueError(f'rescue must be one of {", ".join(RESCUES)}, not {self.rescue!r}')
        if self.area_level < 0:
            raise ValueError(f'area_level must be >= 0, not {self.area_level}')


@dataclass(kw_only=True)
class WalkResult:
    """The accepted trajectories of one walk, and how many solves were rejected on the way."""

    trajectories: list[OptimalSolution]
    rejected: int
    end_reason: str
    rescued: int = 0  # warm steps that failed and were then solved cold
    rescue_seconds: float = 0.0  # time spent in the cold retries of failed warm steps, solved or not


def random_walk(*, solver: IndirectSolver, rng: np.random.Generator, settings: WalkSettings) -> WalkResult:
    """One random walk in the initialization area of ``solver.problem`` (``settings.area_level`` > 0: in its
    extension A_level, from starts uniform there; the step stays η times the ranges of A)."""
    problem = solver.problem
    model = problem.model
    area_lower, area_upper = problem.extended_area(settings.area_level)  # level 0: A itself
    lower, upper = (area_lower, area_upper) if settings.area_level else problem.walk_start_area
    step = settings.eta * (np.asarray(model.initial_area_upper) - np.asarray(model.initial_area_lower))
    rejected = 0
    current = None
    for _ in range(settings.start_attempts):
        candidate = solver.solve(initial_state=rng.uniform(lower, upper))
        if solver.criteria.rejects(candidate) is None:
            current = candidate
            break
        rejected += 1
    if current is None:
        return WalkResult(trajectories=[], rejected=rejected, end_reason='no start solved')
    trajectories = [current]
    end_reason = 'length'
    rescued, rescue_seconds = 0, 0.0
    while len(trajectories) < settings.max_length:
        x_next = current.initial_state + rng.uniform(-step, step)
        if not (np.all(x_next >= area_lower) and np.all(x_next <= area_upper)):
            end_reason = 'left the area'
            break
        started = time.perf_counter()
        candidate = solver.solve(initial_state=x_next, previous=current, fallback=settings.rescue != 'none',
                                 homotopy=settings.rescue == 'cold-and-homotopy')
        if solver.last_path != 'warm':
            rescue_seconds += time.perf_counter() - started  # includes the failed warm attempt
        if solver.criteria.rejects(candidate) is not None:
            rejected += 1
            end_reason = 'solve rejected'
            break
        if solver.last_path != 'warm':
            rescued += 1
        trajectories.append(candidate)
        current.jacobian = None  # only the latest solve's Jacobian starts the next one
        current = candidate
    return WalkResult(trajectories=trajectories, rejected=rejected, end_reason=end_reason, rescued=rescued,
                      rescue_seconds=rescue_seconds)
