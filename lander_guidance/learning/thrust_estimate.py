"""The thrust acceleration estimated in flight, and the policy corrected for it (the QUAD; the landers, with a mass
state: ``lander_thrust_estimate``, chosen by ``make_thrust_estimate``).

A dispersed QUAD flies v̇ = k C1 u1 i_θ / m + g, k = (1 + ε_T)/(1 + ε_m) the factor of its thrust acceleration
(thrust scale over true mass, ``lander_sim.dispersions``), unknown to the guidance. A time-optimal landing's final burn
is at full thrust from the last instant the *nominal* engine stops at the target, so an engine a few per cent weak
stops below it and climbs back (docs/robustness.md). The remedy has two parts.

**The estimate** (``ThrustEstimator``), from what the guidance sees: the states it is shown and the commands it gave.
With the known latency plus delay L + D = n T (the compensated delay; whole control periods T), the velocity shown
at call j + 1 less the one shown at call j is the true change over a period under the command given at call j − n.
The nominal model (RK4 over T) propagates the state shown at call j under that command: Δv̂_j [m/s] its velocity
change, φ_j = Δv̂_j − g T [m/s] the thrust's part of it (g = (0, −g)). The vehicle's velocity does not enter its
derivative and θ(t) depends on u2 alone, so the true change is Δv̂_j + (k − 1) φ_j, and the shown velocities
(v_j + n_j, n_j ~ N(0, σ_v²) per tick and component) give, summed from the first call whose state moved under a
command (call n; the ones before may be the simulator's initial state held over the latency)

    R_j = (v̂_j − v̂_n) − Σ_{i<j} Δv̂_i = c + (k − 1) I_j + n_j,   I_j = Σ_{i<j} φ_i     [m/s, both components],

a straight line in I_j with an unknown intercept c per component (the noise of the first sample). The estimate
is its maximum a posteriori slope under the prior k ~ N(1, σ_k²) of the design set, σ_k² = σ_T² + σ_m²::

    k̂ − 1 = Σ_c S_IR,c / σ_c² / (Σ_c S_II,c / σ_c² + 1 / σ_k²),   σ(k̂) = (Σ_c S_II,c / σ_c² + 1 / σ_k²)^(−1/2),

S the centred sums (co-moments) over the samples so far, σ_c the set's navigation σ of vx and vz [m/s] (a component
without noise: ``EXACT_SIGMA``). No constant is fitted to a flight: the prior and the noise are the set's. Where the
thrust is informative the estimate converges within a fraction of a second (at full thrust I grows 20 m/s per s; at
the QUAD's minimum thrust, 1 m/s per s: σ(k̂) ≈ 0.4 % after a 1.5 s fall under 2 cm/s noise); before, the prior holds
it near 1. Positions are not used (over a few seconds the velocities carry most of the information on k).

**The correction** (``ThrustAdaptedPolicy``), the vehicle made to look nominal to the network:

1. the thrust fraction is the network's over k̂, u1 / k̂ (clipped to the bounds): wherever the bounds allow it, the
   applied thrust acceleration k u1 / k̂ is the nominal one the network asked for;
2. where they cannot — an engine weak at full thrust, the time-optimal problem's burns (``bang_bang``), k̂ < 1 — the
   network is asked at a virtual state whose nominal braking distance is the vehicle's own: a velocity v
   braked at a constant deceleration b stops in v² / (2 b), so vx is shown as vx / √k̂ (the horizontal thrust's
   deceleration is k̂ times the nominal) and vz as vz / √β̂, β̂ = (k̂ a − g) / (a − g), a = C1 U1_MAX / m the full
   thrust acceleration (the vertical net deceleration at full thrust, upright, is β̂ times the nominal). The
   network then starts its final burn where the estimated engine, not the nominal, stops at the target.

A strong engine (k̂ > 1) needs part 1 alone: u1 / k̂ < 1 is within reach (only the minimum thrust, clipped, stays
k̂ times the nominal one). The quadratic-cost problem's thrust is inside its bounds: part 1 alone, either way.

With no dispersions the shown states move exactly as the nominal model predicts: every residual is rounding, k̂
is 1 within ``ROUNDING_SCALE`` and is taken as 1, so the flight is the policy's own, bit for bit. k̂ is kept within
1 ± ``SCALE_BOUND``. One estimator per landing (it keeps its sums and the commands in flight).
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from lander_guidance.learning.policy import check_one_state
from lander_guidance.learning.paired_prediction import PairedPrediction
from lander_sim.dispersions import MASS_STATE, DispersionSet
from lander_sim.models import LandingModel

EXACT_SIGMA = 1e-6  # [m/s] σ of a velocity the navigation shows without noise
ROUNDING_SCALE = 1e-9  # |k̂ − 1| below this is rounding (no dispersions): k̂ = 1, the policy bit for bit
SCALE_BOUND = 0.3  # k̂ within 1 ± this: beyond, a different vehicle, not a dispersion (and β̂ stays > 0)
VELOCITY_STATES = ('vx', 'vz')
THRUST_STATE = 'theta'


def check_estimator_set(*, model: LandingModel, dispersions: DispersionSet) -> DispersionSet:
    """``dispersions`` itself; ValueError for a model that is neither the QUAD (a thrust u1 along θ, no mass state;
    this module) nor a lander (a mass state; ``lander_thrust_estimate``), or a set without a thrust or mass σ (no
    thrust acceleration error to estimate)."""
    from lander_guidance.learning.lander_thrust_estimate import is_lander

    dispersions.checked_for(model)
    names = model.state_names
    quad_like = MASS_STATE not in names and all(name in names for name in (*VELOCITY_STATES, THRUST_STATE))
    if not (quad_like or is_lander(model)):
        raise ValueError(f'the thrust estimate is for the QUAD (a thrust along θ) and the landers (a mass state), '
                         f'not {model.name}')
    if not (dispersions.thrust_scale_sigma > 0.0 or dispersions.mass_sigma > 0.0):
        raise ValueError(f'a thrust estimate needs a thrust_scale_sigma or mass_sigma > 0 in its design set; '
                         f'the set {dispersions.name!r} has neither')
    return dispersions


def make_thrust_estimate(*, policy: Callable[[np.ndarray], np.ndarray], problem, dispersions: DispersionSet,
                         control_rate_hz: float, delay_s: float):
    """(the estimator, ``policy`` corrected for it) for one landing of ``problem``: the QUAD's ``ThrustEstimator``
    and ``ThrustAdaptedPolicy`` (bang-bang on the time-optimal problem), a lander's
    ``lander_thrust_estimate.LanderThrustEstimator`` and ``VirtualMassPolicy``; ``delay_s`` [s] the known state
    latency plus control delay (whole periods). The estimator is fed by ``ThrustEstimatingPolicy``, outermost.
    ValueError: see ``check_estimator_set``."""
    from lander_guidance.learning import lander_thrust_estimate as lander

    model = problem.model
    check_estimator_set(model=model, dispersions=dispersions)
    if lander.is_lander(model):
        estimator = lander.LanderThrustEstimator(model=model, dispersions=dispersions,
                                                 control_rate_hz=control_rate_hz, delay_s=delay_s)
        return estimator, lander.VirtualMassPolicy(policy=policy, model=model, estimator=estimator)
    estimator = ThrustEstimator(model=model, dispersions=dispersions, control_rate_hz=control_rate_hz,
                                delay_s=delay_s)
    return estimator, ThrustAdaptedPolicy(policy=policy, model=model, estimator=estimator,
                                          bang_bang=problem.alpha >= 1.0)


class ThrustEstimator(PairedPrediction):
    """k̂, the factor of the thrust acceleration, from the states shown and the commands given (module docstring).

    Per call: ``observe(state shown)``, then ``command(command given)``.

    :param model: the QUAD's nominal model.
    :param dispersions: the design set: its thrust and mass σ [fractions] the prior, its navigation σ of vx, vz [m/s]
        the measurement noise.
    :param control_rate_hz: the rate [Hz] of the calls, one per period.
    :param delay_s: the known state latency plus control delay [s], whole periods.
    :param physics_dt_s: the largest RK4 step [s] of the prediction.
    :raises ValueError: see ``check_estimator_set``; a delay that is not whole periods.
    """

    def __init__(self, *, model: LandingModel, dispersions: DispersionSet, control_rate_hz: float,
                 delay_s: float = 0.0, physics_dt_s: float = 0.001) -> None:
        check_estimator_set(model=model, dispersions=dispersions)
        if MASS_STATE in model.state_names:
            raise ValueError(f'this estimator is the QUAD\'s; {model.name} has a mass state '
                             '(lander_thrust_estimate.LanderThrustEstimator)')
        super().__init__(model=model, control_rate_hz=control_rate_hz, delay_s=delay_s, physics_dt_s=physics_dt_s)
        self._vx, self._vz = (model.state_names.index(name) for name in VELOCITY_STATES)
        sigma = [dispersions.navigation_sigma.get(name, 0.0) for name in VELOCITY_STATES]
        self._wx, self._wz = (1.0 / max(s, EXACT_SIGMA) ** 2 for s in sigma)  # [(s/m)²]
        self._prior = 1.0 / (dispersions.thrust_scale_sigma ** 2 + dispersions.mass_sigma ** 2)
        self._gravity_step = float(model.parameters['gravity_m_s2']) / control_rate_hz  # g T [m/s]
        # per component (x, z): I and R [m/s], their means, the co-moments S_II and S_IR [m²/s²]
        self._impulse = [0.0, 0.0]
        self._residual = [0.0, 0.0]
        self._count = 0
        self._mean_i = [0.0, 0.0]
        self._mean_r = [0.0, 0.0]
        self._s_ii = [0.0, 0.0]
        self._s_ir = [0.0, 0.0]
        self.scale = 1.0  # k̂
        self.sigma = math.sqrt(1.0 / self._prior)  # σ(k̂)

    def _accumulate(self, *, before: list[float], predicted: list[float], shown: list[float]) -> None:
        for c, i in enumerate((self._vx, self._vz)):
            change = predicted[i] - before[i]
            self._impulse[c] += change + (self._gravity_step if c else 0.0)
            self._residual[c] += (shown[i] - before[i]) - change

    def _add_sample(self) -> None:
        self._count += 1
        for c in (0, 1):
            d_i = self._impulse[c] - self._mean_i[c]
            self._mean_i[c] += d_i / self._count
            self._mean_r[c] += (self._residual[c] - self._mean_r[c]) / self._count
            self._s_ii[c] += d_i * (self._impulse[c] - self._mean_i[c])
            self._s_ir[c] += d_i * (self._residual[c] - self._mean_r[c])
        information = self._wx * self._s_ii[0] + self._wz * self._s_ii[1] + self._prior
        deviation = (self._wx * self._s_ir[0] + self._wz * self._s_ir[1]) / information
        if abs(deviation) < ROUNDING_SCALE:
            deviation = 0.0
        self.scale = 1.0 + min(max(deviation, -SCALE_BOUND), SCALE_BOUND)
        self.sigma = 1.0 / math.sqrt(information)


class ThrustAdaptedPolicy:
    """``policy`` corrected for the estimated thrust acceleration (module docstring): SI state (n,) -> control.

    :param policy: SI state -> control (the network), u1 the thrust fraction of C1.
    :param model: the QUAD's nominal model.
    :param estimator: the landing's ``ThrustEstimator`` (fed by ``ThrustEstimatingPolicy``).
    :param bang_bang: the time-optimal problem (its thrust at its bound on the burns): a weak engine's braking is
        matched by the virtual state too.
    """

    def __init__(self, *, policy: Callable[[np.ndarray], np.ndarray], model: LandingModel,
                 estimator: ThrustEstimator, bang_bang: bool) -> None:
        self.policy = policy
        self.model = model
        self.estimator = estimator
        self.bang_bang = bool(bang_bang)
        self._vx, self._vz = (model.state_names.index(name) for name in VELOCITY_STATES)
        p = model.parameters
        self._full = float(p['c1_N']) * float(model.control_upper[0]) / float(p['mass_kg'])  # a [m/s²]
        self._g = float(p['gravity_m_s2'])

    def virtual_state(self, state: np.ndarray, scale: float) -> np.ndarray:
        """The state whose nominal braking distances are those of an engine ``scale`` = k̂ < 1 (SI)."""
        x = np.array(state, dtype=float)
        braking = (scale * self._full - self._g) / (self._full - self._g)  # β̂
        x[self._vx] /= math.sqrt(scale)
        x[self._vz] /= math.sqrt(braking)
        return x

    def __call__(self, state: np.ndarray) -> np.ndarray:
        scale = self.estimator.scale
        if scale == 1.0:
            return self.policy(state)
        weak = self.bang_bang and scale < 1.0
        u = np.array(self.policy(self.virtual_state(state, scale) if weak else state), dtype=float)
        u[0] = min(max(u[0] / scale, self.model.control_lower[0]), self.model.control_upper[0])
        return u


class ThrustEstimatingPolicy:
    """``policy`` whose states shown and commands given feed ``estimator``: SI state (n,) -> control. The outermost
    wrapper of the chain, so that it sees the navigation state as shown and the command as given."""

    def __init__(self, *, policy: Callable[[np.ndarray], np.ndarray], estimator: ThrustEstimator) -> None:
        self.policy = policy
        self.estimator = estimator

    def __call__(self, state: np.ndarray) -> np.ndarray:
        check_one_state(state, what='the thrust estimate (it keeps state over one landing)')
        self.estimator.observe(state)
        u = self.policy(state)
        self.estimator.command(u)
        return u
