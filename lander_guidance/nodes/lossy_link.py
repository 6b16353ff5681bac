"""A lossy, late link (pure: no rclpy): which messages a relay drops, and when it delivers the others.

Each message is dropped with probability ``drop_probability``; a kept one is delivered ``delay`` [s] after it
arrived, with ``delay`` drawn from a normal law of mean ``delay_mean_s`` and standard deviation
``delay_jitter_s``, clipped at 0. Messages are delivered in the order of their delivery times (a late one can be
overtaken, as over a real link with jitter). The draws come from one seeded generator, in arrival order: the same
seed and the same arrivals give the same drops and delays.
"""
from __future__ import annotations

import heapq
import itertools

import numpy as np


class LossyLink:
    """Drop and delay messages (see the module docstring).

    :param drop_probability: probability in [0, 1) that a message is dropped.
    :param delay_mean_s: mean delay [s], >= 0.
    :param delay_jitter_s: standard deviation of the delay [s], >= 0.
    :param seed: seed of the generator of drops and delays.
    """

    def __init__(self, *, drop_probability: float, delay_mean_s: float, delay_jitter_s: float, seed: int) -> None:
        if not 0.0 <= drop_probability < 1.0:
            raise ValueError(f'drop_probability must be in [0, 1), got {drop_probability}')
        if not (delay_mean_s >= 0.0 and delay_jitter_s >= 0.0):
            raise ValueError(f'delay mean and jitter must be >= 0 s, got {delay_mean_s} and {delay_jitter_s}')
        self.drop_probability = float(drop_probability)
        self.delay_mean_s = float(delay_mean_s)
        self.delay_jitter_s = float(delay_jitter_s)
        self._rng = np.random.default_rng(seed)
        self._queue: list[tuple[float, int, bytes]] = []
        self._order = itertools.count()
        self.received = self.dropped = self.delivered = 0

    def send(self, data: bytes, *, now: float) -> float | None:
        """Take a message arriving at ``now`` [s]; its delivery time [s], or None when it is dropped."""
        self.received += 1
        drop, delay = self._rng.random() < self.drop_probability, self._rng.normal(self.delay_mean_s,
                                                                                    self.delay_jitter_s)
        if drop:
            self.dropped += 1
            return None
        due = now + max(0.0, float(delay))
        heapq.heappush(self._queue, (due, next(self._order), data))
        return due

    def due(self, *, now: float) -> list[bytes]:
        """The messages whose delivery time has come by ``now`` [s], in delivery order (removed from the link)."""
        out = []
        while self._queue and self._queue[0][0] <= now:
            out.append(heapq.heappop(self._queue)[2])
        self.delivered += len(out)
        return out

    @property
    def in_flight(self) -> int:
        return len(self._queue)
