"""A thrust margin for a trained lander policy: the final burn started where an engine δ weaker would start it, and
flown on its stopping curve.

A mass-optimal landing is bang-bang: the final burn is at full thrust from the last instant at which full thrust
still stops the vehicle at the target, so it has no thrust to spare. A thrust a little low, or a mass a little
higher than the navigation reports, and the vertical speed reaches zero below the landing point; the network then
climbs away (it was never shown a state below its stopping curve) and never enters the success region
(docs/robustness.md: the diagnosis, ``bench/dispersion_parts.py``).

The rule, on the state the guidance is shown: h = max(z − z_target, ``MIN_HEIGHT_M``), v_z the vertical speed,
m the mass, φ the thrust axis from the vertical (the model's ``thrust_axis``: SSC u2, RWSC θ, TVR θ + u2, with the
network's u2), g and c1 nominal. While descending (v_z < 0, cos φ > ``MIN_COS_AXIS``), the throttle that stops
the descent at the landing altitude at a constant deceleration is

    u_stop = m (g + v_z² / (2 h)) / (c1 cos φ).

Where u_stop ≥ 1 − δ (the vehicle is on or past the stopping curve of an engine at 1 − δ of its thrust) the thrust
fraction is min(1, u_stop) instead of the network's u1; elsewhere, and for u2 always, the network's. So the final
burn starts δ early, at 1 − δ throttle, and keeps the vehicle on the stopping curve: an engine up to about δ weak
(or a mass that much heavier than reported) is made up from the reserve, and one too strong is throttled down.
The rule holds no state: the same state gives the same control (offline and in the node). δ = 0 is the network
itself.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from lander_sim.models import LandingModel

MASS_STATE = 'm'
THRUST_MARGIN_MAX = 0.5  # a margin above half the thrust would be a different vehicle, not a margin
MIN_HEIGHT_M = 1.0  # [m] floor of the height in the stopping rule (noise near the ground, and below it)
MIN_COS_AXIS = 0.1  # the rule leaves the thrust to the network where its axis is within 84° of horizontal


def check_thrust_margin(*, model: LandingModel, margin: float) -> None:
    """ValueError for a margin that is not a fraction in [0, THRUST_MARGIN_MAX), or a margin > 0 on a model
    without a mass state and a thrust axis (the QUAD)."""
    if not (isinstance(margin, (int, float)) and not isinstance(margin, bool) and math.isfinite(margin)
            and 0.0 <= margin < THRUST_MARGIN_MAX):
        raise ValueError(f'thrust margin must be a fraction in [0, {THRUST_MARGIN_MAX:g}), got {margin!r}')
    if margin > 0.0 and (model.thrust_axis is None or MASS_STATE not in model.state_names):
        raise ValueError(f'a thrust margin is for the landers (a mass state and a thrust axis), not {model.name} '
                         f'(no mass state)')


class ThrustMarginPolicy:
    """``policy`` flown with a thrust margin: SI state (n,) or (B, n) -> control (module docstring).

    :param policy: the network (or any policy), SI state -> control (u1 the thrust fraction of c1).
    :param model: the landing model (a lander: SSC, RWSC or TVR).
    :param margin: δ, the fraction of the thrust held in reserve for the final burn, in [0, THRUST_MARGIN_MAX).
    :raises ValueError: see ``check_thrust_margin``.
    """

    def __init__(self, *, policy: Callable[[np.ndarray], np.ndarray], model: LandingModel, margin: float) -> None:
        check_thrust_margin(model=model, margin=margin)
        self.policy = policy
        self.margin = float(margin)
        names = model.state_names
        self._z, self._vz = model.altitude_index, model.velocity_indices[-1]
        self._m = names.index(MASS_STATE) if MASS_STATE in names else None
        self._axis = model.thrust_axis
        self._z_target = float(model.target[self._z])
        self._c1 = float(model.parameters.get('c1_N', math.nan))
        self._g = float(model.parameters['gravity_m_s2'])

    def stopping_throttle(self, state: np.ndarray, u: np.ndarray) -> np.ndarray:
        """u_stop (module docstring) at ``state`` (n,) or (B, n) with the network's control ``u``; NaN where the
        rule does not apply (not descending, or the thrust axis too far from the vertical)."""
        x, u = np.asarray(state, dtype=float), np.asarray(u, dtype=float)
        cos_axis = np.cos(self._axis(x, u))
        vz = x[..., self._vz]
        height = np.maximum(x[..., self._z] - self._z_target, MIN_HEIGHT_M)
        applies = (vz < 0.0) & (cos_axis > MIN_COS_AXIS)
        with np.errstate(divide='ignore', invalid='ignore'):
            u_stop = x[..., self._m] * (self._g + vz * vz / (2.0 * height)) / (self._c1 * cos_axis)
        return np.where(applies, u_stop, np.nan)

    def __call__(self, state: np.ndarray) -> np.ndarray:
        u = self.policy(state)
        if self.margin == 0.0:
            return u
        if np.ndim(state) == 1:
            return self._one(state, u)
        u_stop = self.stopping_throttle(state, u)
        on_curve = u_stop >= 1.0 - self.margin  # NaN (the rule does not apply) compares False
        if np.any(on_curve):
            u = np.array(u, dtype=float)
            u[..., 0] = np.where(on_curve, np.minimum(1.0, u_stop), u[..., 0])
        return u

    def stopping_throttle_one(self, state: np.ndarray, u: np.ndarray) -> float:
        """``stopping_throttle`` of one state (n,), on floats: the same operations (np.cos on a scalar there too),
        a few µs instead of tens; NaN where the rule does not apply."""
        vz = float(state[self._vz])
        if not vz < 0.0:
            return math.nan
        cos_axis = float(np.cos(self._axis(np.asarray(state), np.asarray(u))))
        if not cos_axis > MIN_COS_AXIS:
            return math.nan
        height = max(float(state[self._z]) - self._z_target, MIN_HEIGHT_M)
        return float(state[self._m]) * (self._g + vz * vz / (2.0 * height)) / (self._c1 * cos_axis)

    def _one(self, state: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``__call__`` for one state, on floats (``stopping_throttle_one``)."""
        u_stop = self.stopping_throttle_one(state, u)
        if not u_stop >= 1.0 - self.margin:  # NaN (the rule does not apply) compares False
            return u
        u = np.array(u, dtype=float)
        u[0] = min(1.0, u_stop)
        return u
