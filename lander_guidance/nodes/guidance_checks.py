"""The checks of the guidance node, pure (no rclpy): which states get a control, which controls are published,
and when the state stream has gone stale.

- :func:`check_state`: the state of a serialized JointState, or the reason it is refused (unreadable, wrong size,
  names other than the model's, non-finite values).
- :func:`check_control`: the policy's output clipped to the control bounds, or the reason it is not published
  (wrong size, non-finite).
- :class:`StaleStateWatch`: fresh or stale from the wall time [s] of the last valid state, with one transition
  event per outage (so that it is warned about once, and its end once).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from lander_sim.joint_state_cdr import JointStateData


@dataclass(frozen=True)
class StateCheck:
    """A checked state: ``msg`` and ``x`` (SI) when usable, else ``problem`` (why it is refused) and ``kind``
    ('unreadable', 'size', 'names' or 'non-finite')."""

    msg: JointStateData | None = None
    x: np.ndarray | None = None
    problem: str = ''
    kind: str = ''

    @property
    def ok(self) -> bool:
        return self.x is not None


def check_state(data: bytes, *, read: Callable[[bytes], JointStateData],
                state_names: Sequence[str]) -> StateCheck:
    """The state carried by ``data`` (``position``, in the order of ``state_names``; an empty name list is read
    positionally), or why it is refused. Never raises for any bytes.

    :param read: the JointState decoder (``JointStateReader('position')``); its ValueError is a refusal.
    """
    try:
        msg = read(data)
    except ValueError as error:
        return StateCheck(problem=str(error), kind='unreadable')
    state_names = tuple(state_names)
    x = np.array(msg.position, dtype=float)
    if x.shape != (len(state_names),):
        return StateCheck(problem=f'{x.size} values, want {len(state_names)}', kind='size')
    if msg.name and tuple(msg.name) != state_names:
        return StateCheck(problem=f'names {list(msg.name)}, want {list(state_names)}', kind='names')
    if not np.all(np.isfinite(x)):
        return StateCheck(problem=f'non-finite values {x.tolist()}', kind='non-finite')
    return StateCheck(msg=msg, x=x)


@dataclass(frozen=True)
class ControlCheck:
    """A control to publish (``u``, clipped to its bounds), or ``problem`` (why nothing is published)."""

    u: np.ndarray | None = None
    problem: str = ''


def check_control(output, *, lower: np.ndarray, upper: np.ndarray) -> ControlCheck:
    """The policy output ``output`` clipped to [``lower``, ``upper``] when it is one finite value per control;
    a NaN is never clipped into range (it is refused)."""
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    try:
        u = np.asarray(output, dtype=float).reshape(-1)
    except (TypeError, ValueError) as error:
        return ControlCheck(problem=f'policy output is not numeric: {error}')
    if u.shape != lower.shape:
        return ControlCheck(problem=f'policy gave {u.size} values, want {lower.size}')
    if not np.all(np.isfinite(u)):
        return ControlCheck(problem=f'policy gave non-finite values {u.tolist()}')
    return ControlCheck(u=np.minimum(np.maximum(u, lower), upper))


def outside(x: np.ndarray, envelope: tuple[np.ndarray, np.ndarray]) -> bool:
    """Whether state ``x`` lies outside the box ``envelope`` = (lower, upper)."""
    low, high = envelope
    return bool(np.any(x < low) or np.any(x > high))


class StaleStateWatch:
    """Fresh/stale state stream: stale once no valid state came for more than ``timeout_s`` [s] of wall time.

    ``seen(now)`` records a valid state; ``update(now)`` returns 'stale' on the call where the stream goes stale,
    'fresh' on the first one after it comes back, and None otherwise; ``stale(now)`` says whether the latest
    valid state is too old to act on. Before any state the stream counts as stale (nothing to act on).
    """

    def __init__(self, *, timeout_s: float, now: float) -> None:
        if not timeout_s > 0:
            raise ValueError(f'timeout_s must be > 0, got {timeout_s}')
        self.timeout_s = float(timeout_s)
        self.last_state = None  # wall time [s] of the last valid state
        self.started = float(now)
        self._reported_stale = False
        self.outages = 0

    def seen(self, now: float) -> None:
        self.last_state = float(now)

    def silence(self, now: float) -> float:
        """Wall time [s] since the last valid state (since the start when there was none)."""
        return float(now) - (self.started if self.last_state is None else self.last_state)

    def stale(self, now: float) -> bool:
        return self.last_state is None or self.silence(now) > self.timeout_s

    def update(self, now: float) -> str | None:
        if self.silence(now) > self.timeout_s:
            if not self._reported_stale:
                self._reported_stale = True
                self.outages += 1
                return 'stale'
            return None
        if self._reported_stale and self.last_state is not None:
            self._reported_stale = False
            return 'fresh'
        return None
