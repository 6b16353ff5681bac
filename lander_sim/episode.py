"""When a landing run ends: the rule shared by the simulator node and the offline evaluation."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

# [s] slack of the time comparisons: tick k's time is k / rate in the simulator node and k × (1 / rate) offline,
# which differ in the last bit; with it, both end a run at the same tick
TIME_TOLERANCE_S = 1e-9


@dataclass(frozen=True, kw_only=True)
class EpisodeLimits:
    """How long a run may last [s], how long it goes on once the target region is entered [s], and the
    altitude [m] below which the vehicle has crashed.

    The paper's state space has no ground: a run that passes slightly below the landing point and
    comes back into the tolerance region counts. ``floor_altitude_m`` ends runs that sink far below it
    (each problem sets its own); the first crossing of z = 0 is evaluated apart.
    """

    floor_altitude_m: float
    time_limit_s: float = 30.0
    after_target_s: float = 2.0


class EpisodeMonitor:
    """Decides, state after state, whether a run is over: crash, target held, or time limit.

    The run ends at the first of: altitude below ``floor_altitude_m`` ('crash'), ``after_target_s`` after
    the state first enters the target region (so that the closest approach is still recorded, and the
    behaviour after it), or ``time_limit_s``.
    """

    def __init__(self, *, altitude_index: int, in_target: Callable[[np.ndarray], bool],
                 limits: EpisodeLimits) -> None:
        self._altitude_index = altitude_index
        self._in_target = in_target
        self._limits = limits
        self.target_reached_at: float | None = None
        self.reason: str | None = None

    def update(self, t: float, x: np.ndarray) -> bool:
        """Record the state ``x`` at time ``t`` [s]; return True when the run is over (see ``reason``)."""
        if not np.all(np.isfinite(x)):
            self.reason = 'non-finite state'
        elif x[self._altitude_index] < self._limits.floor_altitude_m:
            self.reason = 'crash'
        else:
            if self.target_reached_at is None and self._in_target(x):
                self.target_reached_at = t
            if (self.target_reached_at is not None
                    and t - self.target_reached_at >= self._limits.after_target_s - TIME_TOLERANCE_S):
                self.reason = 'target'
            elif t >= self._limits.time_limit_s - TIME_TOLERANCE_S:
                self.reason = 'time limit'
        return self.reason is not None
