"""The thrust acceleration estimated in flight for the landers (a mass state: SSC, RWSC, TVR), and the policy shown
the vehicle's true engine.

**What differs from the QUAD** (``thrust_estimate``). A lander's mass is a state, reported by propellant gauging
(1 + ε_m) times the true one, and it decreases with the mass flow. Its engine applies (1 + ε_T) times the thrust
commanded, its exhaust speed is (1 + ε_Isp) c2 and the Moon's gravity (1 + ε_g) g (``lander_sim.dispersions``).
With m̂ the mass shown, the true thrust acceleration is

    (1 + ε_T) c1 u1 / m_true = k c1 u1 / m̂,   k = (1 + ε_T)(1 + ε_m)   [fraction],

k times the one the nominal model computes from the state shown, whatever the thrust direction (SSC: the control
u2; RWSC: the pitch θ, a state; TVR: θ + u2, and the gimbal torque, ∝ the thrust acceleration too). The mass
shown falls at (1 + ε_m)(1 + ε_T)/(1 + ε_Isp) = k / (1 + ε_Isp) times the nominal flow c1 u1 / c2, and the true
vertical acceleration has −ε_g g more than the nominal one.

**The data** are the QUAD's: with the known latency plus delay L + D = n T (whole control periods T), the state
shown at call j + 1 less the one shown at call j is the true change over a period under the command given at call
j − n. The nominal model (RK4 over T, from the state shown at call j, under that command) predicts it: Δv̂_j
[m/s] and Δm̂_j [kg] (< 0 while firing), φ_j = Δv̂_j − (0, −g T) [m/s] the thrust's part of the velocity change.
The vehicle's velocity does not enter its derivative, the mass changes the thrust acceleration by Δm/m ~ 1e-5
over a period, and the thrust direction is the state shown's (its σ 1e-4 rad, or the control): to first order in
the errors, summed from the first call whose state moved under a command (call n),

    R_v,j = (v̂_j − v̂_n) − Σ_{i<j} Δv̂_i = c_v + a I_j + e_g G_j + n_v,j    [m/s, x and z],
    R_m,j = (m̂_j − m̂_n) − Σ_{i<j} Δm̂_i = c_m + ρ M_j + n_m,j             [kg],

I_j = Σ_{i<j} φ_i [m/s], G_j = (0, −g T (j − n)) [m/s], M_j = Σ_{i<j} Δm̂_i [kg]; a = k − 1, ρ = k/(1 + ε_Isp) − 1
≈ a − ε_Isp (the products of two errors, ~1e-4, are dropped), e_g = ε_g; c_v, c_m unknown intercepts (the noise
of the first sample), n the navigation noise of the sample (σ_v [m/s], σ_n [kg] of the set; a state without noise:
``EXACT_SIGMA``, ``EXACT_MASS_SIGMA_KG``).

**The estimate** is the maximum a posteriori (a, e_g) under the design set's priors a ~ N(0, σ_k²),
σ_k² = σ_T² + σ_m², ε_Isp ~ N(0, σ_Isp²), e_g ~ N(0, σ_g²). ε_Isp appears in the mass channel alone, so it is
marginalised there in closed form: the mass channel's slope ρ̂ = S_MR / S_MM, of variance σ_ρ² = σ_n² / S_MM, is a
measurement of a of variance σ_Isp² + σ_ρ² (a noiseless gauge gives ρ exactly, and k to σ_Isp at the first
firing). With S the centred sums (co-moments) over the samples, w = 1/σ² per channel:

    J = [[1/σ_k² + Σ_c w_c S_II,c + 1/(σ_Isp² + σ_ρ²),  w_z S_IG],      b = [Σ_c w_c S_IR,c + ρ̂/(σ_Isp² + σ_ρ²),
         [w_z S_IG,                                     1/σ_g² + w_z S_GG]],     w_z S_GR]

(I_x has no gravity part; a σ of 0 in the set drops its parameter), (â, ê_g) = J⁻¹ b, k̂ = 1 + â, σ(k̂) =
√(J⁻¹)_aa. The steering errors are left out: a thrust direction off by δ [rad] adds δ times the impulse across the
thrust, so it biases â by at most |δ|/2 (≤ 1e-3 for SSC's 0.1° bias at 1σ, 1e-4 for TVR's 0.01° gimbal bias;
RWSC's thrust follows its θ, shown to 1e-4 rad). No constant is fitted to a flight: the priors and the noise are
the set's.
At the landers' full thrust (about 4 m/s²) and 5 cm/s noise, σ(k̂) is about 0.3 % after 1 s of burn, below 0.1 %
after 3 s and 0.05 % after 7 s (synthetic flights under the default set, ``test/test_lander_thrust_estimate.py``);
before the first burn the prior holds it, and at the first firing the gauge gives k to σ_Isp.

**The correction** (``VirtualMassPolicy``): the policy (the network, and the delay compensation, the margin and the
regulator around it) is shown the mass m̂ / k_b, so that the nominal model of the state it sees has the vehicle's
own thrust acceleration k̂ c1 u1 / m̂, and its own deceleration at full thrust straight up:

    k_b c1 / m̂ − g = k̂ c1 / m̂ − (1 + ê_g) g,   k_b = k̂ − ê_g g m̂ / c1.

The network then starts its final burn where the estimated engine, not the nominal, stops at the target (a
mass-optimal burn at full thrust), and a thrust margin inside it holds its reserve against the estimate's error
instead of the engine's. The mass flow of the virtual vehicle is the nominal one (its error, ~1 % of a ~1 % mass
change over a landing, is left). A quadratic-cost lander's thrust is matched the same way (u1 unchanged: the
network's thrust for the lighter, or heavier, vehicle). The navigation filter stays outside the correction
(``make_policy``): it is shown the mass as the gauge reports it, which its model explains, not the virtual mass,
which steps as k̂ moves (on TVR-MOC a filter shown the virtual mass took the step at the first firing as an
innovation and the vehicle stopped 31 m above the target; docs/robustness.md).

With no dispersions the shown states move exactly as the nominal model predicts: every residual is zero or
rounding, |â| and |ê_g| stay below ``ROUNDING_SCALE`` and are taken as 0, the mass shown is the mass, and the
flight is the policy's own, bit for bit. k̂ is kept within 1 ± ``SCALE_BOUND``. One estimator per landing.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from lander_guidance.learning.paired_prediction import PairedPrediction
from lander_sim.dispersions import MASS_STATE, DispersionSet
from lander_sim.models import LandingModel

EXACT_SIGMA = 1e-6  # [m/s] σ of a velocity the navigation shows without noise
EXACT_MASS_SIGMA_KG = 1e-6  # [kg] σ of a mass shown without noise (a gauging bias, no noise)
ROUNDING_SCALE = 1e-9  # |â|, |ê_g| below this are rounding (no dispersions): 0, the policy bit for bit
SCALE_BOUND = 0.3  # k̂ within 1 ± this: beyond, a different vehicle, not a dispersion
VELOCITY_STATES = ('vx', 'vz')


def is_lander(model: LandingModel) -> bool:
    """Whether ``model`` has a mass state and the landers' velocities (the estimate of this module)."""
    return MASS_STATE in model.state_names and all(name in model.state_names for name in VELOCITY_STATES)


class LanderThrustEstimator(PairedPrediction):
    """k̂, the factor of the thrust acceleration over the nominal one of the mass shown, and ê_g, the gravity's
    relative error, from the states shown and the commands given (module docstring).

    Per call: ``observe(state shown)``, then ``command(command given)``.

    :param model: the lander's nominal model (a mass state, c1_N and gravity_m_s2 parameters).
    :param dispersions: the design set: its thrust and mass σ, Isp σ and gravity σ [fractions] the priors, its
        navigation σ of vx, vz [m/s] and m [kg] the measurement noise.
    :param control_rate_hz: the rate [Hz] of the calls, one per period.
    :param delay_s: the known state latency plus control delay [s], whole periods.
    :param physics_dt_s: the largest RK4 step [s] of the prediction.
    :raises ValueError: a model without a mass state, a set without a thrust or mass σ, a delay that is not whole
        periods.
    """

    def __init__(self, *, model: LandingModel, dispersions: DispersionSet, control_rate_hz: float,
                 delay_s: float = 0.0, physics_dt_s: float = 0.001) -> None:
        if not is_lander(model):
            raise ValueError(f'the lander thrust estimate needs a mass state and vx, vz, not {model.name}')
        if not (dispersions.thrust_scale_sigma > 0.0 or dispersions.mass_sigma > 0.0):
            raise ValueError(f'a thrust estimate needs a thrust_scale_sigma or mass_sigma > 0 in its design set; '
                             f'the set {dispersions.name!r} has neither')
        dispersions.checked_for(model)
        super().__init__(model=model, control_rate_hz=control_rate_hz, delay_s=delay_s, physics_dt_s=physics_dt_s)
        names = model.state_names
        self._vx, self._vz = (names.index(name) for name in VELOCITY_STATES)
        self._m = names.index(MASS_STATE)
        sigma = dispersions.navigation_sigma
        self._wx, self._wz = (1.0 / max(sigma.get(name, 0.0), EXACT_SIGMA) ** 2 for name in VELOCITY_STATES)
        self._wm = 1.0 / max(sigma.get(MASS_STATE, 0.0), EXACT_MASS_SIGMA_KG) ** 2  # [1/kg²]
        self._prior_a = 1.0 / (dispersions.thrust_scale_sigma ** 2 + dispersions.mass_sigma ** 2)
        self._isp_variance = dispersions.isp_sigma ** 2
        self._prior_g = 1.0 / dispersions.gravity_sigma ** 2 if dispersions.gravity_sigma > 0.0 else None
        self._gravity_step = float(model.parameters['gravity_m_s2']) / control_rate_hz  # g T [m/s]
        # the running sums y = (I_x, R_x, I_z, G, R_z, M, R_m) [m/s ×5, kg ×2], their means and co-moments
        self._sums = np.zeros(7)
        self._count = 0
        self._mean = np.zeros(7)
        self._comoment = np.zeros((7, 7))
        self.scale = 1.0  # k̂
        self.gravity_deviation = 0.0  # ê_g
        self.sigma = math.sqrt(1.0 / self._prior_a)  # σ(k̂)

    def _accumulate(self, *, before: list[float], predicted: list[float], shown: list[float]) -> None:
        s = self._sums
        vx, vz, m = self._vx, self._vz, self._m
        change_x = predicted[vx] - before[vx]
        change_z = predicted[vz] - before[vz]
        change_m = predicted[m] - before[m]
        s[0] += change_x
        s[1] += (shown[vx] - before[vx]) - change_x
        s[2] += change_z + self._gravity_step
        s[3] -= self._gravity_step
        s[4] += (shown[vz] - before[vz]) - change_z
        s[5] += change_m
        s[6] += (shown[m] - before[m]) - change_m

    def _add_sample(self) -> None:
        self._count += 1
        d = self._sums - self._mean
        self._mean += d / self._count
        self._comoment += np.outer(d, self._sums - self._mean)
        c = self._comoment
        # (I_x, R_x, I_z, G, R_z, M, R_m) = 0..6
        j_aa = self._prior_a + self._wx * c[0, 0] + self._wz * c[2, 2]
        b_a = self._wx * c[0, 1] + self._wz * c[2, 4]
        if c[5, 5] > 0.0:  # the mass channel: ρ̂, a measurement of a of variance σ_Isp² + σ_ρ²
            variance = self._isp_variance + 1.0 / (self._wm * c[5, 5])
            j_aa += 1.0 / variance
            b_a += (c[5, 6] / c[5, 5]) / variance
        if self._prior_g is None:
            a, e_g, var_a = b_a / j_aa, 0.0, 1.0 / j_aa
        else:
            j_ag = self._wz * c[2, 3]
            j_gg = self._prior_g + self._wz * c[3, 3]
            b_g = self._wz * c[3, 4]
            det = j_aa * j_gg - j_ag * j_ag
            a = (j_gg * b_a - j_ag * b_g) / det
            e_g = (j_aa * b_g - j_ag * b_a) / det
            var_a = j_gg / det
        if abs(a) < ROUNDING_SCALE:
            a = 0.0
        if abs(e_g) < ROUNDING_SCALE:
            e_g = 0.0
        self.scale = 1.0 + min(max(a, -SCALE_BOUND), SCALE_BOUND)
        self.gravity_deviation = e_g
        self.sigma = math.sqrt(var_a)


class VirtualMassPolicy:
    """``policy`` shown the mass whose nominal engine is the estimated one (module docstring): SI state (n,) ->
    control, the control the policy's own.

    :param policy: SI state -> control (the network, with whatever wraps it inside).
    :param model: the lander's nominal model.
    :param estimator: the landing's ``LanderThrustEstimator`` (fed by ``thrust_estimate.ThrustEstimatingPolicy``).
    """

    def __init__(self, *, policy: Callable[[np.ndarray], np.ndarray], model: LandingModel,
                 estimator: LanderThrustEstimator) -> None:
        self.policy = policy
        self.model = model
        self.estimator = estimator
        self._m = model.state_names.index(MASS_STATE)
        self._g_over_c1 = float(model.parameters['gravity_m_s2']) / float(model.parameters['c1_N'])  # [1/kg]

    def braking_scale(self, state: np.ndarray) -> float:
        """k_b = k̂ − ê_g g m̂ / c1 at ``state`` (SI): the factor of the mass shown's thrust acceleration whose
        nominal full-thrust deceleration is the estimated vehicle's."""
        e_g = self.estimator.gravity_deviation
        scale = self.estimator.scale
        if e_g == 0.0:
            return scale
        return scale - e_g * self._g_over_c1 * float(state[self._m])

    def virtual_state(self, state: np.ndarray) -> np.ndarray:
        """The state with the mass m̂ / k_b (SI)."""
        x = np.array(state, dtype=float)
        x[self._m] /= self.braking_scale(state)
        return x

    def __call__(self, state: np.ndarray) -> np.ndarray:
        if self.estimator.scale == 1.0 and self.estimator.gravity_deviation == 0.0:
            return self.policy(state)
        return self.policy(self.virtual_state(state))
