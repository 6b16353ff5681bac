"""Which states of a DNN-driven flight get an optimal label: near the target, where the flight departs from the
optimal trajectory from its start, and before a failure (plus a few uniform in time, as plain data aggregation
takes them). Pure: flight arrays in, tick indices with their reasons out."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lander_sim.problems import Problem

NEAR_TARGET, DEPARTURE, BEFORE_FAILURE, UNIFORM, HOVER = 'near-target', 'departure', 'before-failure', 'uniform', 'hover'
START = 'start'  # the flight's own start, whose optimal landing is stored with the picks
REASONS = (NEAR_TARGET, DEPARTURE, BEFORE_FAILURE, UNIFORM, HOVER, START)  # stored as their index


@dataclass(frozen=True, kw_only=True)
class PickSettings:
    """How many states of one flight are picked, and by which rules (distances in tolerance units,
    ``Problem.tolerance_units_distance``).

    - near the target: up to ``near_target_states`` ticks, evenly spaced in time, among those within
      ``near_target_units`` of the target but outside the success region;
    - departure: the first tick at which the flown state is ``departure_units[k]`` or more from the optimal
      state at the same time (the optimal trajectory from the flight's start), for each k;
    - before a failure (a flight that never enters the success region): ``failure_states`` ticks evenly spaced
      from the first departure (or the start) to the closest approach, that one included;
    - uniform: ``uniform_states`` ticks evenly spaced inside the flight up to its first entry (or its end);
    - hover: up to ``hover_pairs`` ticks inside the success region (labelled with the hover control).
    At most ``max_states`` optimal labels per flight, taken in the order of the rules above. The start (tick 0)
    is never picked: its optimal trajectory is the flight's reference, stored with the labels anyway.
    """

    near_target_units: float = 5.0
    near_target_states: int = 4
    departure_units: tuple[float, ...] = (1.0, 3.0, 10.0)
    failure_states: int = 4
    uniform_states: int = 2
    hover_pairs: int = 20
    max_states: int = 12

    def __post_init__(self) -> None:
        counts = (self.near_target_states, self.failure_states, self.uniform_states, self.hover_pairs)
        if min(counts) < 0 or self.max_states < 1:
            raise ValueError('state counts must be >= 0 and max_states >= 1')
        if not self.near_target_units > 1.0 or any(not u > 0.0 for u in self.departure_units):
            raise ValueError('near_target_units must exceed 1 (the success region) and departures be > 0')


@dataclass(frozen=True, kw_only=True)
class Pick:
    tick: int
    reason: str


def _evenly(indices: np.ndarray, count: int) -> list[int]:
    """``count`` entries of ``indices`` evenly spaced over it (all of them when it is that short)."""
    if count <= 0 or indices.size == 0:
        return []
    if indices.size <= count:
        return [int(i) for i in indices]
    return [int(indices[round(k)]) for k in np.linspace(0, indices.size - 1, count)]


def departure_distances(*, problem: Problem, times: np.ndarray, states: np.ndarray,
                        optimal_times: np.ndarray, optimal_states: np.ndarray) -> np.ndarray:
    """Tolerance units between each flown state and the optimal state at the same time (SI states; after the
    optimal t_f the optimal state is its final one)."""
    reference = np.column_stack([np.interp(times, optimal_times, optimal_states[:, j])
                                 for j in range(optimal_states.shape[1])])
    target = np.nan_to_num(np.asarray(problem.model.target, dtype=float))
    return problem.tolerance_units_distance(states - reference + target)


def pick_states(*, problem: Problem, times: np.ndarray, states: np.ndarray, settings: PickSettings,
                optimal: tuple[np.ndarray, np.ndarray] | None = None) -> list[Pick]:
    """The picked ticks of a flight (``times`` (K+1,) [s], SI ``states`` (K+1, n)), in time order, each once.
    ``optimal`` = (times [s], SI states) of the optimal trajectory from ``states[0]``; without it no departure
    is found. Ticks inside the success region are picked as ``HOVER`` only."""
    distance = problem.tolerance_units_distance(states)
    inside = np.array([problem.in_success_region(x) for x in states])
    entered = np.flatnonzero(inside)
    end = int(entered[0]) if entered.size else len(states) - 1
    closest = int(np.argmin(distance))
    labels: list[Pick] = []
    taken: set[int] = set()

    def take(ticks: list[int], reason: str) -> None:
        for tick in ticks:
            if tick > 0 and tick not in taken and not inside[tick] and len(labels) < settings.max_states:
                taken.add(tick)
                labels.append(Pick(tick=tick, reason=reason))

    near = np.flatnonzero((distance <= settings.near_target_units) & ~inside)
    take(_evenly(near, settings.near_target_states), NEAR_TARGET)
    departures: list[int] = []
    if optimal is not None:
        gap = departure_distances(problem=problem, times=times, states=states, optimal_times=optimal[0],
                                  optimal_states=optimal[1])
        for units in sorted(settings.departure_units):
            beyond = np.flatnonzero(gap[:end + 1] >= units)
            if beyond.size:
                departures.append(int(beyond[0]))
        take(departures, DEPARTURE)
    if not entered.size:
        first = departures[0] if departures else 0
        take(_evenly(np.arange(first, closest + 1), settings.failure_states), BEFORE_FAILURE)
    uniform = _evenly(np.arange(0, end + 1), settings.uniform_states + 2)[1:-1]  # interior ticks only
    take(uniform, UNIFORM)
    labels.sort(key=lambda pick: pick.tick)
    hover = [Pick(tick=tick, reason=HOVER) for tick in _evenly(entered, settings.hover_pairs)]
    return sorted(labels + hover, key=lambda pick: pick.tick)
