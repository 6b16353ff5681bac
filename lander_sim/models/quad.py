"""QUAD: a quadcopter in the vertical plane (Sánchez-Sánchez & Izzo 2018, with ERRATA.md).

State x = (x [m], z [m], vx [m/s], vz [m/s], θ [rad]), θ from the vertical; controls u1 ∈ [0.05, 1]
(thrust fraction of C1) and u2 ∈ [-1, 1] (pitch-rate fraction of C2). Running cost
L = (1-α)(γ1 C1² u1² + γ2 C2² u2²) + α; free final time. SI units throughout (no scaling needed).

H = λr·v + λv·(C1 u1/m i_θ + g) + λθ C2 u2 + L, with i_θ = (sin θ, cos θ), i_τ = (cos θ, -sin θ).

Time-optimal (α = 1): H = 1 + λr·v + λv·(C1 u1/m i_θ + g) + λθ C2 u2 is linear in both controls, so both are
bang-bang: u1 on σ1 = λv·i_θ (U1_MAX where σ1 < 0, U1_MIN where σ1 > 0), u2 on σ2 = λθ (+1 where λθ < 0, -1
where λθ > 0). u2 has singular arcs (λθ ≡ 0, ERRATA.md). There λ̇θ = -(C1 u1/m) λv·i_τ = 0 gives λv ∥ i_θ, and
the minimum over u1 needs i_θ = -λv/|λv|: σ1 = -|λv| < 0, so u1 = U1_MAX on the arc. λ̈θ = 0 then gives
u2 = (λz sin θ - λx cos θ)/(C2 σ1) = (λvx λz - λvz λx)/(C2 |λv|²) on the arc, and Kelley's condition
∂λ̈θ/∂u2 = (C1 C2 U1_MAX/m) σ1 = -(C1 C2 U1_MAX/m)|λv| < 0 holds wherever λv ≠ 0 (``singular_u2_control``).
"""
from __future__ import annotations

import math

from lander_sim.models.base import LandingModel, SingularArcLaw, jitable

MASS = 1.0  # kg
GRAVITY = 9.81  # m/s^2
C1 = 20.0  # N, maximum thrust
C2 = 2.0  # rad/s, maximum pitch rate
U1_MIN = 0.05  # minimum thrust fraction
U1_MAX = 1.0
U2_MAX = 1.0
U2_MIN = -1.0  # the pitch-rate bounds apart: a dispersed vehicle's may be off centre (optimal/dispersed.py)
GAMMA1 = 1.0  # 1/N^2
GAMMA2 = 1.0  # s^2/rad^2


@jitable
def dynamics(x, u, out):
    """dx/dt: ṙ = v, v̇ = C1 u1/m i_θ + g, θ̇ = C2 u2."""
    thrust_acceleration = C1 * u[0] / MASS
    theta = x[4]
    out[0] = x[2]
    out[1] = x[3]
    out[2] = thrust_acceleration * math.sin(theta)
    out[3] = thrust_acceleration * math.cos(theta) - GRAVITY
    out[4] = C2 * u[1]


@jitable
def running_cost(u, alpha):
    """L(u) = (1-α)(γ1 C1² u1² + γ2 C2² u2²) + α  [N² resp. 1]."""
    return (1.0 - alpha) * (GAMMA1 * C1 * C1 * u[0] * u[0] + GAMMA2 * C2 * C2 * u[1] * u[1]) + alpha


@jitable
def hamiltonian(y, u, alpha):
    """H(x, λ, u) = L(u) + λ·f(x, u); y = (x, z, vx, vz, θ, λx, λz, λvx, λvz, λθ)."""
    thrust_acceleration = C1 * u[0] / MASS
    theta = y[4]
    return (running_cost(u, alpha)
            + y[5] * y[2] + y[6] * y[3]
            + y[7] * thrust_acceleration * math.sin(theta)
            + y[8] * (thrust_acceleration * math.cos(theta) - GRAVITY)
            + y[9] * C2 * u[1])


@jitable
def thrust_switching(y, alpha):
    """σ1 = λv·i_θ = (m/C1) ∂H/∂u1 at α = 1: u1 = U1_MAX where σ1 < 0, U1_MIN where σ1 > 0."""
    return y[7] * math.sin(y[4]) + y[8] * math.cos(y[4])


@jitable
def pitch_switching(y, alpha):
    """σ2 = λθ = ∂H/∂u2 / C2 at α = 1: u2 = +1 where σ2 < 0, -1 where σ2 > 0."""
    return y[9]


@jitable
def pitch_switching_rate(y, alpha):
    """dσ2/dt = λ̇θ = -(C1 U1_MAX/m) λv·i_τ at the thrust of a singular u2 arc (u1 = U1_MAX there); it vanishes
    with λv·i_τ whatever u1 > 0 is, so its zero marks the entry of the arc from a coast as well."""
    return -C1 * U1_MAX / MASS * (y[7] * math.cos(y[4]) - y[8] * math.sin(y[4]))


@jitable
def singular_u2_control(y, alpha, out):
    """u on a singular u2 arc (λθ ≡ 0, α = 1): u1 = U1_MAX and u2 from λ̈θ = 0.

    With u1 constant, λ̈θ = -(C1 u1/m)(λ̇v·i_τ + θ̇ λv·di_τ/dθ) = -(C1 u1/m)(λz sin θ - λx cos θ - C2 u2 σ1),
    so u2 = (λz sin θ - λx cos θ)/(C2 σ1) (NaN where σ1 = 0). Off the arc the same u2 keeps λ̇θ constant.
    """
    sigma = thrust_switching(y, alpha)
    drift = y[6] * math.sin(y[4]) - y[5] * math.cos(y[4])
    out[0] = U1_MAX
    out[1] = drift / (C2 * sigma) if sigma != 0.0 else math.nan


@jitable
def unconstrained_control(y, alpha):
    """Stationary point of H in (u1, u2), before the bounds (α < 1): H is quadratic and separable.

    ∂H/∂u1 = (C1/m) λv·i_θ + 2(1-α)γ1 C1² u1 = 0,  ∂H/∂u2 = C2 λθ + 2(1-α)γ2 C2² u2 = 0.
    """
    theta = y[4]
    switching = y[7] * math.sin(theta) + y[8] * math.cos(theta)  # λv·i_θ
    weight = 2.0 * (1.0 - alpha)
    return -switching / (weight * GAMMA1 * C1 * MASS), -y[9] / (weight * GAMMA2 * C2)


@jitable
def _box_control(y, alpha):
    """u* = argmin of H over the box: the stationary point clipped to the bounds (α < 1), the bang-bang law
    on σ1, σ2 at α = 1 (a zero switching function gives the lower bound of u1, u2 = 0)."""
    if alpha >= 1.0:
        sigma1, sigma2 = thrust_switching(y, alpha), pitch_switching(y, alpha)
        u2 = U2_MIN if sigma2 > 0.0 else U2_MAX if sigma2 < 0.0 else 0.0
        return (U1_MAX if sigma1 < 0.0 else U1_MIN), u2
    u1, u2 = unconstrained_control(y, alpha)
    return min(max(u1, U1_MIN), U1_MAX), min(max(u2, U2_MIN), U2_MAX)


@jitable
def optimal_control(y, alpha, out):
    """u* = argmin of H over the box (``_box_control``)."""
    out[0], out[1] = _box_control(y, alpha)


@jitable
def switching_functions(y, alpha, out):
    """Functions whose zeros are the kinks of u*(t) (a control meets a bound; at α = 1 σ1 and σ2, twice
    each): the integrator stops there."""
    if alpha >= 1.0:
        out[0] = out[1] = thrust_switching(y, alpha)
        out[2] = out[3] = pitch_switching(y, alpha)
        return
    u1, u2 = unconstrained_control(y, alpha)
    out[0] = u1 - U1_MIN
    out[1] = u1 - U1_MAX
    out[2] = u2 - U2_MIN
    out[3] = u2 - U2_MAX


@jitable
def rhs_with_control(y, u, alpha, out):
    """d(x, λ)/dt at a given control u: ẋ = ∂H/∂λ, λ̇r = 0, λ̇v = -λr, λ̇θ = -∂H/∂θ = -(C1 u1/m) λv·i_τ."""
    theta = y[4]
    sin_theta = math.sin(theta)
    cos_theta = math.cos(theta)
    thrust_acceleration = C1 * u[0] / MASS
    out[0] = y[2]
    out[1] = y[3]
    out[2] = thrust_acceleration * sin_theta
    out[3] = thrust_acceleration * cos_theta - GRAVITY
    out[4] = C2 * u[1]
    out[5] = 0.0
    out[6] = 0.0
    out[7] = -y[5]
    out[8] = -y[6]
    out[9] = -thrust_acceleration * (y[7] * cos_theta - y[8] * sin_theta)


@jitable
def augmented_rhs(y, alpha, out):
    """d(x, λ)/dt under u = u*(x, λ, α)."""
    rhs_with_control(y, _box_control(y, alpha), alpha, out)


QUAD = LandingModel(
    name='quad',
    state_names=('x', 'z', 'vx', 'vz', 'theta'),
    state_units=('m', 'm', 'm/s', 'm/s', 'rad'),
    control_names=('u1', 'u2'),
    control_units=('1 (thrust / 20 N)', '1 (pitch rate / 2 rad/s)'),
    control_lower=(U1_MIN, U2_MIN),
    control_upper=(U1_MAX, U2_MAX),
    target=(0.0, 0.0, 0.0, 0.0, 0.0),
    initial_area_lower=(-5.0, 2.5, -1.0, -1.0, -math.pi / 10),
    initial_area_upper=(5.0, 20.0, 1.0, 1.0, math.pi / 10),
    position_indices=(0, 1),
    velocity_indices=(2, 3),
    angle_indices=(4,),
    altitude_index=1,
    parameters={'mass_kg': MASS, 'gravity_m_s2': GRAVITY, 'c1_N': C1, 'c2_rad_s': C2,
                'u1_min': U1_MIN, 'gamma1_1_N2': GAMMA1, 'gamma2_s2_rad2': GAMMA2},
    dynamics=dynamics,
    optimal_control=optimal_control,
    augmented_rhs=augmented_rhs,
    rhs_with_control=rhs_with_control,
    switching_functions=switching_functions,
    n_switching=4,
    hamiltonian=hamiltonian,
    running_cost=running_cost,
    control_guess=(MASS * GRAVITY / C1, 0.0),
    # time-optimal (α = 1): u2 has singular arcs (λθ ≡ 0), and u1 is bang-bang as well (min thrust, then max)
    singular_arc=SingularArcLaw(control_index=1, switching=pitch_switching, switching_rate=pitch_switching_rate,
                                control=singular_u2_control, secondary_index=0,
                                secondary_switching=thrust_switching),
)
