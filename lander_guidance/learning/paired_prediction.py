"""The nominal one-period prediction of each state shown, paired with the command that moved it: the common part of
the in-flight thrust estimates (``learning.thrust_estimate``, ``learning.lander_thrust_estimate``).

With the known latency plus delay L + D = n T (whole control periods T), the state shown at call j + 1 is the true
state moved over a period by the command given at call j − n. ``PairedPrediction`` keeps the last n + 1 commands
(clipped as the actuators clip them) and, from call n on, hands each subclass the state shown before (as floats),
its nominal prediction over one period under that command (RK4, SI) and the state shown now (``_accumulate``), then
asks it for the estimate after the new sample (``_add_sample``). The calls before n, and a shown state that is not
finite, leave the estimate as it is.
"""
from __future__ import annotations

import collections
import math

import numpy as np

from lander_guidance.learning.prediction import delay_periods
from lander_sim.integrator import Propagator
from lander_sim.models import LandingModel


class PairedPrediction:
    """Base of the thrust estimators (module docstring). Per call: ``observe(state shown)``, then
    ``command(command given)``; subclasses set ``scale`` and implement ``_accumulate`` and ``_add_sample``.

    :param model: the nominal model.
    :param control_rate_hz: the rate [Hz] of the calls, one per period.
    :param delay_s: the known state latency plus control delay [s], whole periods.
    :param physics_dt_s: the largest RK4 step [s] of the prediction.
    :raises ValueError: a delay that is not whole periods.
    """

    scale: float

    def __init__(self, *, model: LandingModel, control_rate_hz: float, delay_s: float, physics_dt_s: float) -> None:
        self.model = model
        self.periods = delay_periods(delay_s=delay_s, control_rate_hz=control_rate_hz)
        propagator = Propagator(model=model, duration=1.0 / control_rate_hz, physics_dt=physics_dt_s)
        # its compiled RK4 called directly on a command already clipped: the same arithmetic, without the checks
        self._propagator = propagator
        self._rk4 = propagator._propagate  # None without numba: the propagator itself
        self._rk4_args = (propagator._dt_model, propagator.steps, np.empty(0))
        self._scales = propagator._scales
        self._lower = tuple(float(v) for v in model.control_lower)
        self._upper = tuple(float(v) for v in model.control_upper)
        self._commands: collections.deque = collections.deque(maxlen=self.periods + 1)
        self._calls = 0
        self._previous: tuple[np.ndarray, list[float]] | None = None  # the state shown last, and as floats

    def observe(self, state: np.ndarray) -> float:
        """Take the state shown at this call (SI); k̂ after it."""
        call = self._calls
        self._calls += 1
        if call < self.periods:
            return self.scale
        x = np.asarray(state, dtype=float)
        shown = x.tolist()
        if not all(map(math.isfinite, shown)):
            return self.scale
        if self._previous is not None:
            before, before_list = self._previous
            command = self._commands[0]
            predicted = (self._rk4(before / self._scales, command, *self._rk4_args) * self._scales
                         if self._rk4 is not None else self._propagator(before, command)).tolist()
            self._accumulate(before=before_list, predicted=predicted, shown=shown)
        self._previous = (x, shown)
        self._add_sample()
        return self.scale

    def command(self, command: np.ndarray) -> None:
        """Take the command given at this call (control units; clipped to the bounds as the actuators clip it)."""
        self._commands.append(np.array([min(max(float(value), low), high)
                                        for value, low, high in zip(command, self._lower, self._upper)]))

    def _accumulate(self, *, before: list[float], predicted: list[float], shown: list[float]) -> None:
        """Add one period's residuals: the state shown before, its nominal prediction and the state shown now (SI)."""
        raise NotImplementedError

    def _add_sample(self) -> None:
        """Update the estimate after a sample."""
        raise NotImplementedError
