"""A guard on the network's data domain: a landing that starts outside it is flown by a fallback network.

A network knows only the states its data hold. TVR's walks start from vertical descents (x = vx = θ = ω = 0, the
pinned components of ``Problem.walk_start_area``) and step 2 % of A's width at a time, so the TVR-MOC network has
seen lateral states within a small fraction of A: from uniform A it lands 4.4 % (RESULTS.md), and it fails even
from states with the attitude zeroed and a few metres of lateral offset. The TVR-QC network lands from all of A.

The guard measures how far the state shown lies from the primary network's domain, d = |(x_i − p_i)/τ_i| over the
pinned components i (p_i their pinned value, τ_i the success tolerance of their group), and decides once per
landing:

- d ≤ ``radius_tu``: the primary network flies the landing;
- d > ``radius_tu``: the fallback network flies it, to the end (switching back mid-flight was measured and lost
  landings the fallback alone lands: the primary fails from states within a tolerance unit of its domain too).

The decision is taken on the mean of the states shown over the landing's first ``window_s``, which the fallback
flies: the network that lands from anywhere is the one to fly while in doubt (the TVR-MOC network, flown even half a
second from off the vertical, can fire its engine with the gimbal at its limit and kick the attitude out of the
fallback's reach). The first state shown carries the navigation noise (TVR's default set: 0.38 tolerance units of it at
×1, 0.76 at ×2, against a radius of 0.5), its mean over 0.2 s (20 states) about a fifth of that. ``window_s`` = 0: the
first state shown decides alone. The guard is stateful: one per landing, or ``reset``. A non-finite state shown
is left out of the mean (the network asked refuses it by its own checks).
"""
from __future__ import annotations

import functools
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from lander_guidance.learning.terminal import state_tolerances
from lander_sim.problems import Problem


@functools.lru_cache(maxsize=8)
def _load(path: str):
    from lander_guidance.learning.policy import load_policy

    return load_policy(path)


def load_fallback(model: str | Path, *, like) -> Callable[[np.ndarray], np.ndarray]:
    """The fallback network ``model``: a problem's name (its shipped model) or a model directory, loaded once per
    process; ``PolicyLoadError`` for an unreadable one, ValueError for one whose states or controls are not those
    of ``like`` (the primary network, when it names them)."""
    from lander_guidance.learning.policy import default_model_dir
    from lander_sim.problems import PROBLEMS

    path = default_model_dir(str(model)) if str(model) in PROBLEMS else Path(model)
    network = _load(str(path))
    for what in ('state_columns', 'control_names'):
        mine, theirs = getattr(network, what), getattr(like, what, None)
        if theirs is not None and tuple(mine) != tuple(theirs):
            raise ValueError(f'the fallback network {path} has {what} {list(mine)}, the network flown {list(theirs)}')
    return network


def check_fallback(*, problem: Problem, model: str | Path, primary_dir: str | Path | None = None) -> None:
    """Refuse a fallback that cannot fly: a problem whose walks pin no state (ValueError), a model that does not
    load (``PolicyLoadError``) or whose states or controls are not those of the network of ``primary_dir`` (None:
    the problem's shipped one; ValueError)."""
    from lander_guidance.learning.policy import default_model_dir, load_policy

    guarded_components(problem)
    load_fallback(model, like=load_policy(primary_dir or default_model_dir(problem.name)))


def pinned_components(problem: Problem) -> np.ndarray:
    """The state indices the problem's walk-start area pins to one value (its data's domain; empty for a problem
    whose walks start anywhere in A)."""
    lower, upper = (np.asarray(bound, dtype=float) for bound in problem.walk_start_area)
    return np.flatnonzero(lower == upper)


def guarded_components(problem: Problem) -> np.ndarray:
    """``pinned_components``; ValueError for a problem whose walks pin none (no domain to guard)."""
    pinned = pinned_components(problem)
    if pinned.size == 0:
        raise ValueError(f'{problem.name}: its walks start anywhere in A, so there is no domain to guard')
    return pinned


def domain_distance_tu(*, problem: Problem, state: np.ndarray) -> float:
    """d [tolerance units]: the distance of ``state`` (SI) from the walk starts' pinned components (module
    docstring). ValueError for a problem whose walks pin none."""
    pinned = guarded_components(problem)
    value = np.asarray(problem.walk_start_area[0], dtype=float)[pinned]
    tolerances = state_tolerances(problem)[pinned]
    return float(np.linalg.norm((np.asarray(state, dtype=float)[pinned] - value) / tolerances))


class DomainGuardPolicy:
    """``primary`` for a landing that starts within ``radius_tu`` of its data's domain, ``fallback`` for one that
    does not (module docstring): SI state (n,) -> control (m,).

    :param primary: the problem's own network (or any policy), SI state -> control.
    :param fallback: the network flown from outside the domain; the same model's states and controls.
    :param problem: the landing problem (its walk-start area and tolerances).
    :param radius_tu: [tolerance units] ≥ 0, the radius of the domain.
    :param control_rate_hz: [Hz] the rate the guard is called at.
    :param window_s: [s] ≥ 0: the mean of the states shown over the first ``window_s`` decides (the fallback flies
        until then); 0: the first state shown.
    :raises ValueError: a radius or a window that is negative or not finite; a problem without a domain.
    """

    def __init__(self, *, primary: Callable[[np.ndarray], np.ndarray], fallback: Callable[[np.ndarray], np.ndarray],
                 problem: Problem, radius_tu: float, control_rate_hz: float, window_s: float = 0.0) -> None:
        if not (math.isfinite(radius_tu) and radius_tu >= 0.0):
            raise ValueError(f'the domain radius must be a non-negative number of tolerance units, not {radius_tu!r}')
        if not (math.isfinite(window_s) and window_s >= 0.0):
            raise ValueError(f'the guard\'s window must be a non-negative number of seconds, not {window_s!r}')
        guarded_components(problem)
        self.primary, self.fallback, self.problem = primary, fallback, problem
        self.radius_tu = float(radius_tu)
        self.window_steps = max(int(round(window_s * float(control_rate_hz))), 1)  # states averaged
        self.reset()

    def reset(self) -> None:
        """A new landing: undecided, nothing averaged."""
        self.chosen: str | None = None  # 'primary' or 'fallback' once decided
        self.decided_at_tu: float | None = None  # d of the mean state at the decision
        self._sum: np.ndarray | None = None
        self._count = 0

    def __call__(self, state: np.ndarray) -> np.ndarray:
        if self.chosen is None:
            x = np.asarray(state, dtype=float)
            if np.all(np.isfinite(x)):
                self._sum = x.copy() if self._sum is None else self._sum + x
                self._count += 1
                if self._count >= self.window_steps:
                    self.decided_at_tu = domain_distance_tu(problem=self.problem, state=self._sum / self._count)
                    self.chosen = 'primary' if self.decided_at_tu <= self.radius_tu else 'fallback'
        return (self.primary if self.chosen == 'primary' else self.fallback)(state)
