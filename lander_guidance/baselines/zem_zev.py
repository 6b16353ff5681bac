"""ZEM/ZEV feedback guidance (Guo, Hawkins & Wie 2013), with an attitude loop where the model steers its attitude.

The energy-optimal feedback of a point mass under constant gravity g, from position r and velocity v (SI, relative
to the landing point, which is at rest) to r_f = v_f = 0 in a time to go t:

    a = 6 ZEM / t² - 2 ZEV / t,  ZEM = r_f - (r + v t + g t²/2),  ZEV = v_f - (v + g t),

a the commanded thrust acceleration. t is the free final time of the same energy-optimal problem, the positive root
of its optimality condition (H(t_f) = 0; D'Souza 1997):

    (|g|²/2) t⁴ - 2 |v|² t² - 12 (r·v) t - 18 |r|² = 0.

Near the target t → 0 and the gains grow without bound; t is kept at ``min_time_to_go_s`` or more.

The command to controls, by model: the thrust fraction is a's component along the current thrust axis times m/c1
(the thrust is not spent while the vehicle still turns), clipped to the bounds. SSC points its thrust freely:
u2 = the direction of a from the vertical. QUAD and RWSC steer the pitch rate, u2 = k_θ (θ_d - θ) / (rate bound),
θ_d the direction of a. TVR steers by the gimbal torque: the angular acceleration k_p (θ_d - θ) - k_d ω is asked of
ω̇ = -(c1 u1 / (m R)) sin u2, and θ_d is held at 0 within ``upright_within_s`` of the target (time to go), so
that the slow attitude arrives upright. On TVR this does not land (docs/robustness.md says why: the lateral
acceleration it asks near the end needs a tilt the gimbal cannot make and take back within TVR's 0.02° tolerance).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lander_sim.models import quad, rwsc, tvr
from lander_sim.models.moon import C1_N
from lander_sim.problems import Problem


@dataclass(frozen=True, kw_only=True)
class AttitudeGains:
    """The attitude loop: ``angle_gain`` k_θ [1/s] (pitch rate) or k_p [1/s²] with ``rate_gain`` k_d [1/s]
    (TVR); ``min_time_to_go_s`` [s], the floor of t; ``upright_within_s`` [s] (0: never upright early)."""

    angle_gain: float = 0.0
    rate_gain: float = 0.0
    min_time_to_go_s: float = 1.0
    upright_within_s: float = 0.0


# Gains per model: the QUAD turns at up to 2 rad/s (a 0.05 s attitude loop); RWSC at up to 0.07 rad/s (a 2 s loop);
# TVR's gimbal gives at most (c1/(m R)) sin 10° ≈ 2.5e-3 rad/s² (a critically damped loop of about 20 s).
GAINS = {
    'quad': AttitudeGains(angle_gain=20.0, min_time_to_go_s=0.4),
    'ssc': AttitudeGains(min_time_to_go_s=2.0),
    'rwsc': AttitudeGains(angle_gain=0.5, min_time_to_go_s=2.0),
    'tvr': AttitudeGains(angle_gain=0.0025, rate_gain=0.1, min_time_to_go_s=2.0, upright_within_s=20.0),
}


def time_to_go(*, r: np.ndarray, v: np.ndarray, gravity: float) -> float:
    """The positive real root t [s] of (g²/2) t⁴ - 2|v|² t² - 12 (r·v) t - 18|r|² = 0 (the largest, should there be
    more than one); 0 at the target."""
    roots = np.roots([0.5 * gravity * gravity, 0.0, -2.0 * float(v @ v), -12.0 * float(r @ v),
                      -18.0 * float(r @ r)])
    real = roots.real[(np.abs(roots.imag) <= 1e-9 * max(1.0, float(np.abs(roots).max()))) & (roots.real > 0.0)]
    return float(real.max()) if real.size else 0.0


def zem_zev_acceleration(*, r: np.ndarray, v: np.ndarray, gravity: float, t_go: float) -> np.ndarray:
    """a = 6 ZEM/t² - 2 ZEV/t [m/s²] toward r_f = v_f = 0, gravity (0, -g)."""
    g = np.array([0.0, -gravity])
    zem = -(r + v * t_go + 0.5 * g * t_go * t_go)
    zev = -(v + g * t_go)
    return 6.0 * zem / (t_go * t_go) - 2.0 * zev / t_go


class ZemZevPolicy:
    """ZEM/ZEV guidance for ``problem`` as a policy: SI state (n_state,) -> control (n_control,), like ``Policy``.

    :param problem: the landing problem (any of the eight; the law is the same for both objectives).
    :param gains: the attitude loop and the floor of the time to go (default ``GAINS`` of the model).
    """

    def __init__(self, *, problem: Problem, gains: AttitudeGains | None = None) -> None:
        model = problem.model
        self.problem = problem
        self.model_name = model.name
        self.gains = gains or GAINS[model.name]
        self.gravity = float(model.parameters['gravity_m_s2'])
        self.lower = np.asarray(model.control_lower, dtype=float)
        self.upper = np.asarray(model.control_upper, dtype=float)
        names = model.state_names
        self._theta = names.index('theta') if 'theta' in names else None
        self._omega = names.index('omega') if 'omega' in names else None
        self._mass = names.index('m') if 'm' in names else None
        self.max_thrust_n = quad.C1 if model.name == 'quad' else C1_N

    def __call__(self, state: np.ndarray) -> np.ndarray:
        x = np.asarray(state, dtype=float)
        r, v = x[0:2], x[2:4]
        g = self.gains
        t_go = max(time_to_go(r=r, v=v, gravity=self.gravity), g.min_time_to_go_s)
        a = zem_zev_acceleration(r=r, v=v, gravity=self.gravity, t_go=t_go)
        mass = quad.MASS if self._mass is None else x[self._mass]
        direction = math.atan2(a[0], a[1])  # from the vertical
        if g.upright_within_s and t_go <= g.upright_within_s:
            direction = 0.0
        u = np.empty(2)
        if self._theta is None:  # SSC: the thrust points where it is asked to
            u[0] = float(np.hypot(a[0], a[1])) * mass / self.max_thrust_n
            u[1] = direction
            return np.clip(u, self.lower, self.upper)
        theta = x[self._theta]
        along = a[0] * math.sin(theta) + a[1] * math.cos(theta)  # TVR: the gimbal's deflection left out
        u[0] = min(max(along * mass / self.max_thrust_n, self.lower[0]), self.upper[0])
        error = direction - theta
        if self.model_name == 'quad':
            u[1] = g.angle_gain * error / quad.C2
        elif self.model_name == 'rwsc':
            u[1] = g.angle_gain * error / rwsc.C3_RAD_S
        else:  # TVR: the gimbal torque gives ω̇ = -(c1 u1 / (m R)) sin u2
            wanted = g.angle_gain * error - g.rate_gain * x[self._omega]
            authority = self.max_thrust_n * u[0] / (mass * tvr.LEVER_ARM_M)
            u[1] = 0.0 if authority <= 0.0 else -math.asin(min(max(wanted / authority, -1.0), 1.0))
        return np.clip(u, self.lower, self.upper)
