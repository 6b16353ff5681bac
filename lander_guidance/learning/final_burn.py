"""The thrust margin latched on the final burn: the reserve held while it is needed, spent where no engine within the
margin can stop outside the success region.

The stateless margin (``margin.ThrustMarginPolicy``) replaces the network's thrust only where the vehicle is on or past
the stopping curve of an engine δ weaker (u_stop ≥ 1 − δ, ``stopping_throttle``). Ahead of that curve the network
flies, and on the final burn of a mass-optimal landing the network gives full thrust there: an engine stronger than
believed (or a vehicle lighter than the navigation reports) decelerates more than the curve, falls ahead of it, gets
the network's full thrust back and stops h (1 − a_curve / a_full) above the landing point — 11-14 m for an engine
3 % strong handed back 125-150 m up, outside the landers' 10 m position tolerance (docs/robustness.md). Navigation noise hid it: a noisy state switches the
stateless rule on and off, and its lower throttle carries the vehicle down.

This rule keeps state over a landing, in three phases:

1. **Before the final burn** the network flies (bit for bit). The rule is armed once the network coasts (u1 < ½)
   while descending ahead of the curve (u_stop < 1 − δ): a start burn (the network at full thrust, or a state
   already past the curve) never arms it. While the network coasts, the curve is tested on the thrust axis the
   state sets, its steering control u2 taken as 0 (``coasting_stopping_throttle``: SSC the vertical, TVR the
   gimbal centred, RWSC θ as ever): a coasting network's u2 points no thrust, and on a u2 near ±90° the axis's
   cos φ alone put the vehicle "past the curve" (SSC-MOC seed 0's landing 14 at ×2: latched 5.4 s after the
   start, at 1911 m and −0.4 m/s, it fired full thrust sideways in 0.3-1 s pulses, about 3 s in all).
2. **On the final burn** (armed, then the vehicle reaches the curve): on or past the curve the thrust is
   min(1, u_stop), as the stateless rule's; ahead of it, min(u1, u_stop) — the network's coast, or where it fires,
   the throttle that stops the vehicle at the landing altitude, never more. A strong engine is then throttled down
   to the stopping curve instead of stopping high.
3. **The end of the burn at full thrust**, once even an engine δ stronger, pointed straight down (the shortest stop),
   would stop within ``stop_band_m`` of the landing altitude: h − v_z² / (2 ((1 + δ) c1 / m − g)) ≤ stop_band_m.
   From the curve of the engine δ weak, every engine within ±δ stops between the landing altitude and that band;
   the reserve is spent where it is no longer needed.

Each phase, once entered, holds until the landing is over (``reset``; a fresh policy per landing in ``make_policy``),
so navigation noise cannot toggle it. Where the stopping rule does not apply (not descending, the thrust axis too far
from the vertical) the network's u1 is flown; u2 is always the network's. One state at a time (it keeps state).
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from lander_guidance.learning.policy import check_one_state
from lander_guidance.learning.margin import MASS_STATE, ThrustMarginPolicy
from lander_sim.models import LandingModel

NETWORK_COASTING = 0.5  # the network's u1 (a bang-bang final burn) below this: its engine is off
MARGIN_RULES = ('stateless', 'final-burn')  # the rules of a thrust margin (``make_policy``'s thrust_margin_rule)


def check_margin_rule(rule: str) -> str:
    """``rule`` itself; ValueError naming the known rules otherwise."""
    if rule not in MARGIN_RULES:
        raise ValueError(f'unknown thrust margin rule {rule!r}; known: {", ".join(MARGIN_RULES)}')
    return rule


def idle_rule_note(*, thrust_margin: float, rule: str) -> str | None:
    """Why ``rule`` does nothing with ``thrust_margin`` (a fraction of the thrust), or None: a rule other than the
    default on a margin of 0 flies the bare network, which a caller should refuse or say."""
    if rule != MARGIN_RULES[0] and not thrust_margin:
        return f'thrust margin rule {rule!r} with a thrust margin of 0 flies the network bare'
    return None


class FinalBurnMarginPolicy:
    """``policy`` flown with a thrust margin latched on its final burn: SI state (n,) -> control (module docstring).

    :param policy: the network (or any policy), SI state -> control (u1 the thrust fraction of c1).
    :param model: the landing model (a lander: SSC, RWSC or TVR).
    :param margin: δ, the fraction of the thrust held in reserve, in (0, ``margin.THRUST_MARGIN_MAX``).
    :param stop_band_m: [m] > 0, the height above the landing altitude within which an engine δ strong must stop
        before the reserve is spent (``make_policy``: half the problem's position tolerance).
    :raises ValueError: a margin that is not a fraction in (0, 0.5), a model without a mass state and a thrust axis,
        or a band that is not a finite number > 0.
    """

    def __init__(self, *, policy: Callable[[np.ndarray], np.ndarray], model: LandingModel, margin: float,
                 stop_band_m: float) -> None:
        if not margin:
            raise ValueError('the final-burn rule needs a thrust margin > 0')
        self._stopping = ThrustMarginPolicy(policy=policy, model=model, margin=margin)  # checks the margin
        if not (isinstance(stop_band_m, (int, float)) and math.isfinite(stop_band_m) and stop_band_m > 0.0):
            raise ValueError(f'stop band must be a finite height > 0 [m], got {stop_band_m!r}')
        self.policy = policy
        self.margin = float(margin)
        self.stop_band_m = float(stop_band_m)
        self._z, self._vz = model.altitude_index, model.velocity_indices[-1]
        self._m = model.state_names.index(MASS_STATE)
        self._z_target = float(model.target[self._z])
        self._c1 = float(model.parameters['c1_N'])
        self._g = float(model.parameters['gravity_m_s2'])
        self.reset()

    def reset(self) -> None:
        """Forget the landing: the next state starts before the final burn."""
        self.armed = False
        self.on_final_burn = False
        self.at_full_thrust = False

    def __call__(self, state: np.ndarray) -> np.ndarray:
        check_one_state(state, what='the final-burn rule (it keeps state over one landing)')
        u = self.policy(state)
        u_stop = self._stopping.stopping_throttle_one(state, u)  # NaN where the rule does not apply
        network_u1 = float(u[0])
        on_curve = 1.0 - self.margin
        if not self.on_final_burn:
            curve = u_stop if network_u1 >= NETWORK_COASTING else self.coasting_stopping_throttle(state, u)
            if curve < on_curve and network_u1 < NETWORK_COASTING:
                self.armed = True
            if not (self.armed and curve >= on_curve):
                return u
            self.on_final_burn = True
        if math.isnan(u_stop):
            return u
        if not self.at_full_thrust:
            self.at_full_thrust = self.strong_engine_stop_m(state) <= self.stop_band_m
        u = np.array(u, dtype=float)
        if self.at_full_thrust:
            u[0] = 1.0
        elif u_stop >= on_curve:
            u[0] = min(1.0, u_stop)
        else:
            u[0] = min(network_u1, u_stop)
        return u

    def coasting_stopping_throttle(self, state: np.ndarray, u: np.ndarray) -> float:
        """The stopping throttle of ``state`` on the thrust axis the state sets, the steering control u2 at 0 (SSC:
        the vertical; TVR: θ, the gimbal centred; RWSC: θ, as always): the curve test while the network coasts. Its
        u2 then points no thrust (SSC-MOC's network coasts with it anywhere from −π to π) and, on an axis near the
        horizontal, u_stop ≥ 1 − δ would start the final burn at full thrust sideways, far ahead of the curve."""
        steering = np.array(u, dtype=float)
        steering[1:] = 0.0
        return self._stopping.stopping_throttle_one(state, steering)

    def strong_engine_stop_m(self, state: np.ndarray) -> float:
        """[m] The height above the landing altitude at which an engine δ stronger than nominal, at full thrust
        pointed straight down, would stop the descent: h − v_z² / (2 a), a = (1 + δ) c1 / m − g; −inf where it
        could not decelerate (a ≤ 0)."""
        deceleration = (1.0 + self.margin) * self._c1 / float(state[self._m]) - self._g
        if not deceleration > 0.0:
            return -math.inf
        vz = float(state[self._vz])
        return float(state[self._z]) - self._z_target - vz * vz / (2.0 * deceleration)
