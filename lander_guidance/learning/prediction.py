"""Latency and delay compensation for a policy: the state it is shown, predicted over the known delays with the
nominal model and the commands already given.

With a state latency L and a control delay D, both whole control periods T (L + D = n T), the state shown at tick k
is x(t_k − L), and the command given now acts from t_k + D. The state that command meets is x(t_k + D): the one
shown, propagated over L + D under the commands that act in between, which are the last n commands given (the
oldest first; before n have been given, the simulator's initial held control, the lower bound clipped to zero).
``DelayCompensatedPolicy`` propagates the shown state through them (the nominal model, RK4 at ``physics_dt_s``)
and asks the policy at the prediction. It keeps the last n commands: one instance per landing.
"""
from __future__ import annotations

import collections
import math
from typing import Callable

import numpy as np

from lander_sim.integrator import Propagator
from lander_sim.models import LandingModel

PERIOD_TOLERANCE = 1e-6  # a delay within this many periods of a whole number is that number


def delay_periods(*, delay_s: float, control_rate_hz: float) -> int:
    """``delay_s`` [s] (>= 0) as whole control periods; ValueError when it is not a whole number of them."""
    if not (isinstance(delay_s, (int, float)) and math.isfinite(delay_s) and delay_s >= 0.0):
        raise ValueError(f'compensated delay must be a finite number of seconds >= 0, got {delay_s!r}')
    periods = delay_s * control_rate_hz
    whole = round(periods)
    if abs(periods - whole) > PERIOD_TOLERANCE:
        raise ValueError(f'compensated delay {delay_s:g} s is {periods:g} control periods at {control_rate_hz:g} Hz; '
                         'only whole periods are compensated')
    return int(whole)


class DelayCompensatedPolicy:
    """``policy`` asked at the state predicted ``delay_s`` ahead (module docstring): SI state (n,) -> control.

    :param policy: SI state -> control.
    :param model: the nominal model the prediction uses.
    :param delay_s: L + D [s], a whole number of control periods (0: the policy itself, unchanged).
    :param control_rate_hz: the rate [Hz] the policy is called at, one call per period.
    :param physics_dt_s: the largest RK4 step [s] of the prediction.
    :raises ValueError: a delay that is negative or not a whole number of periods.
    """

    def __init__(self, *, policy: Callable[[np.ndarray], np.ndarray], model: LandingModel, delay_s: float,
                 control_rate_hz: float, physics_dt_s: float = 0.001) -> None:
        self.policy = policy
        self.model = model
        self.periods = delay_periods(delay_s=delay_s, control_rate_hz=control_rate_hz)
        self._propagate = Propagator(model=model, duration=1.0 / control_rate_hz, physics_dt=physics_dt_s)
        initial = model.clip_control(np.zeros(model.n_control))
        self._commands = collections.deque([initial] * self.periods, maxlen=max(self.periods, 1))

    def predicted(self, state: np.ndarray) -> np.ndarray:
        """The shown state propagated through the commands in flight (SI)."""
        x = np.asarray(state, dtype=float)
        for command in (self._commands if self.periods else ()):
            x = self._propagate(x, command)
        return x

    def __call__(self, state: np.ndarray) -> np.ndarray:
        if not self.periods:
            return self.policy(state)
        u = self.policy(self.predicted(state))
        self._commands.append(self.model.clip_control(np.asarray(u, dtype=float)))
        return u
