"""TVR: a thrust-vectoring rocket landing on the Moon (Sánchez-Sánchez & Izzo 2018, with ERRATA.md).

State x = (x, z, vx, vz, θ, ω, m), in SI (m, m, m/s, m/s, rad, rad/s, kg) outside and in model units inside the
functions below (1000 m, 1000 m, 100 m/s, 100 m/s, 1 rad, 0.1 rad/s, 10,000 kg; time 10 s). θ is the pitch from the
vertical. Controls u1 ∈ [0, 1] (thrust fraction of c1 = 44 kN) and u2 ∈ [-φ, φ] (gimbal angle from the body axis, rad,
φ = 10°). Free final time, free final mass, θ(t_f) = ω(t_f) = 0.

ṙ = v, v̇ = c1 u1/m t̂ + g, θ̇ = ω, ω̇ = -(c1 u1/(m R)) t̂·i_τ, ṁ = -c1 u1/c2, g = (0, -g),
with t̂ = i_{θ+u2} = (sin(θ+u2), cos(θ+u2)), i_τ = (cos θ, -sin θ), so t̂·i_τ = sin u2; lever arm R = 300 m.
Running cost (non-dimensional, γ1 = 1): L = α (c1/c2) u1 + (1-α) (c1²/c2) u1².

H = L + λr·v + λv·(c1 u1/m t̂ + g) + λθ ω - λω (c1 u1/(m R)) sin u2 - λm c1 u1/c2
  = L + λr·v + λv·g + λθ ω + (c1 u1/m) λ_aux·t̂ - λm c1 u1/c2,  with λ_aux = λv - (λω/R) i_τ.
"""
from __future__ import annotations

import math

from lander_sim.models._thrust import propellant_cost, thrust_fraction
from lander_sim.models.base import LandingModel, SingularArcLaw, jitable
from lander_sim.models.moon import (C1, C2, GRAVITY, LANDER_PARAMETERS, LENGTH_M, MASS_KG, SPEED_M_S,
                                     TIME_S)

LEVER_ARM_M = 300.0  # R, characteristic length of the torque
GIMBAL_MAX = 10.0 * math.pi / 180.0  # φ, rad
LEVER_ARM = LEVER_ARM_M / LENGTH_M  # 0.3
U1_MAX = 1.0


@jitable
def dynamics(x, u, out):
    """dx/dt: ṙ = v, v̇ = c1 u1/m t̂ + g, θ̇ = ω, ω̇ = -(c1 u1/(m R)) sin u2, ṁ = -c1 u1/c2, t̂ = i_{θ+u2}."""
    thrust_acceleration = C1 * u[0] / x[6]
    direction = x[4] + u[1]
    out[0] = x[2]
    out[1] = x[3]
    out[2] = thrust_acceleration * math.sin(direction)
    out[3] = thrust_acceleration * math.cos(direction) - GRAVITY
    out[4] = x[5]
    out[5] = -thrust_acceleration * math.sin(u[1]) / LEVER_ARM
    out[6] = -C1 * u[0] / C2


@jitable
def running_cost(u, alpha):
    """L(u) = α (c1/c2) u1 + (1-α) (c1²/c2) u1² (non-dimensional)."""
    return propellant_cost(u[0], alpha, C1, C2)


@jitable
def hamiltonian(y, u, alpha):
    """H(x, λ, u) = L(u) + λ·f(x, u); y = (x, z, vx, vz, θ, ω, m, λx, λz, λvx, λvz, λθ, λω, λm)."""
    thrust_acceleration = C1 * u[0] / y[6]
    direction = y[4] + u[1]
    return (running_cost(u, alpha)
            + y[7] * y[2] + y[8] * y[3]
            + y[9] * thrust_acceleration * math.sin(direction)
            + y[10] * (thrust_acceleration * math.cos(direction) - GRAVITY)
            + y[11] * y[5]
            - y[12] * thrust_acceleration * math.sin(u[1]) / LEVER_ARM
            - y[13] * C1 * u[0] / C2)


@jitable
def gimbal_offset(y):
    """wrap(angle(t̂*) - θ) ∈ [-π, π]: the angle from i_θ to the unconstrained best direction t̂* = -λ_aux/|λ_aux|.

    With λ_aux·i_θ = λv·i_θ and λ_aux·i_τ = λv·i_τ - λω/R (i_θ ⊥ i_τ), it is atan2(-λ_aux·i_τ, -λ_aux·i_θ): no
    normalisation, and 0 when λ_aux = 0.
    """
    theta = y[4]
    sin_theta = math.sin(theta)
    cos_theta = math.cos(theta)
    aux_theta = y[9] * sin_theta + y[10] * cos_theta
    aux_tau = y[9] * cos_theta - y[10] * sin_theta - y[12] / LEVER_ARM
    return math.atan2(-aux_tau, -aux_theta)


@jitable
def gimbal_angle(y):
    """The gimbal law: u2 = clip(gimbal_offset, -φ, φ), the angle nearest to t̂* within the gimbal's range."""
    return min(max(gimbal_offset(y), -GIMBAL_MAX), GIMBAL_MAX)


@jitable
def thrust_switching(y, u2, alpha):
    """σ = (c2/c1) ∂H/∂u1 at u1 = 0 = α + (c2/m) S - λm, with S = λ_aux·t̂ = λv·i_{θ+u2} - (λω/R) sin u2.

    S is taken at the actual (possibly gimbal-limited) u2, not -|λ_aux|.
    """
    direction = y[4] + u2
    aligned = y[9] * math.sin(direction) + y[10] * math.cos(direction) - y[12] * math.sin(u2) / LEVER_ARM
    return alpha + C2 * aligned / y[6] - y[13]


@jitable
def optimal_control(y, alpha, out):
    """u* = argmin of H over the box.

    For u1 > 0 the u2-part of H is (c1 u1/m) λ_aux·i_{θ+u2} = -(c1 u1/m)|λ_aux| cos(θ + u2 - angle(t̂*)), smallest
    at the gimbal angle nearest (in angle) to t̂*: u2 = clip(gimbal_offset, -φ, φ); then u1 by the thrust law with
    that u2 (λ_aux·t̂ of the actual t̂, not -|λ_aux|).
    """
    u2 = gimbal_angle(y)
    out[0] = thrust_fraction(thrust_switching(y, u2, alpha), alpha, C1)
    out[1] = u2


@jitable
def switching_functions(y, alpha, out):
    """Zero where the unconstrained u1 meets 0 (σ) and 1 (σ + 2(1-α) c1), and where t̂* crosses a gimbal limit.

    The gimbal ones also change sign where the offset wraps at ±π (t̂* opposite to i_θ): u2 jumps there between -φ
    and +φ, which are equally good (H and σ are continuous), so an integrator only splits a step for nothing.
    """
    offset = gimbal_offset(y)
    u2 = min(max(offset, -GIMBAL_MAX), GIMBAL_MAX)
    sigma = thrust_switching(y, u2, alpha)
    out[0] = sigma
    out[1] = sigma + 2.0 * (1.0 - alpha) * C1
    out[2] = offset + GIMBAL_MAX
    out[3] = offset - GIMBAL_MAX


@jitable
def rhs_with_control(y, u, alpha, out):
    """d(x, λ)/dt at a given control u: ẋ = ∂H/∂λ and λ̇ = -∂H/∂x with u fixed (at u* the envelope theorem).

    λ̇r = 0, λ̇v = -λr, λ̇θ = -(c1 u1/m) λv·i_τ(θ+u2) with i_τ(ψ) = (cos ψ, -sin ψ) (the torque term, ∝ sin u2,
    does not depend on θ), λ̇ω = -λθ, λ̇m = (c1 u1/m²) S with S = λv·t̂ - (λω/R) sin u2 = λ_aux·t̂.
    """
    direction = y[4] + u[1]
    sin_direction = math.sin(direction)
    cos_direction = math.cos(direction)
    sin_u2 = math.sin(u[1])
    mass = y[6]
    thrust_acceleration = C1 * u[0] / mass
    out[0] = y[2]
    out[1] = y[3]
    out[2] = thrust_acceleration * sin_direction
    out[3] = thrust_acceleration * cos_direction - GRAVITY
    out[4] = y[5]
    out[5] = -thrust_acceleration * sin_u2 / LEVER_ARM
    out[6] = -C1 * u[0] / C2
    out[7] = 0.0
    out[8] = 0.0
    out[9] = -y[7]
    out[10] = -y[8]
    out[11] = -thrust_acceleration * (y[9] * cos_direction - y[10] * sin_direction)
    out[12] = -y[11]
    out[13] = thrust_acceleration / mass * (y[9] * sin_direction + y[10] * cos_direction
                                            - y[12] * sin_u2 / LEVER_ARM)


@jitable
def augmented_rhs(y, alpha, out):
    """d(x, λ)/dt under u = u*(x, λ, α): the gimbal-limited u2, then u1 from λ_aux·t̂ at that u2."""
    u2 = gimbal_angle(y)
    u = (thrust_fraction(thrust_switching(y, u2, alpha), alpha, C1), u2)
    rhs_with_control(y, u, alpha, out)


@jitable
def singular_switching(y, alpha):
    """σ at the gimbal law's u2 (``thrust_switching``): u1 = 1 where σ < 0, 0 where σ > 0 (α = 1)."""
    return thrust_switching(y, gimbal_angle(y), alpha)


@jitable
def _thrust_direction_rates(y):
    """At the gimbal law's u2, with ψ = θ + u2: (u2, sin ψ, cos ψ, P, Q, Ṡ), where
    P = λvx cos ψ - λvz sin ψ, Q = λvx sin ψ + λvz cos ψ and, u2 constant, S = λ_aux·t̂ moves at
    Ṡ = -λx sin ψ - λz cos ψ + ω P + (λθ/R) sin u2."""
    u2 = gimbal_angle(y)
    direction = y[4] + u2
    sin_direction = math.sin(direction)
    cos_direction = math.cos(direction)
    along = y[9] * cos_direction - y[10] * sin_direction
    across = y[9] * sin_direction + y[10] * cos_direction
    rate = -y[7] * sin_direction - y[8] * cos_direction + y[5] * along + y[11] * math.sin(u2) / LEVER_ARM
    return u2, sin_direction, cos_direction, along, across, rate


@jitable
def singular_switching_rate(y, alpha):
    """dσ/dt with the gimbal at a limit (u2 constant): (c2/m) dS/dt, the ṁ and λ̇m terms cancelling; dS/dt
    (``_thrust_direction_rates``) has no u1."""
    rate = _thrust_direction_rates(y)[5]
    return C2 * rate / y[6]


@jitable
def singular_control(y, alpha, out):
    """u on a singular thrust arc (σ ≡ 0, gimbal at a limit): u1 from σ̈ = 0 (α = 1), with

    σ̇ = (c2/m) Ṡ and σ̈ = (c2/m) S̈ + (c1 u1/m²) Ṡ, where
    S̈ = D - 2 (c1 u1/(m R)) P sin u2,  D = 2ω(λz sin ψ - λx cos ψ) - ω² Q
    (P, Q and Ṡ as in ``_thrust_direction_rates``),
    so u1 = m R D / (c1 (2 P sin u2 - R Ṡ/c2)); NaN where that denominator vanishes. On the arc Ṡ = 0, and
    Kelley's condition for a minimum, ∂σ̈/∂u1 = (c1/m²)(Ṡ - 2 c2 P sin u2/R) ≤ 0, is P sin u2 ≥ 0. Off the
    arc the same u1 keeps σ̇ constant, so an integrated arc holds σ̇ at its value at the junction.
    """
    u2, sin_direction, cos_direction, along, across, rate = _thrust_direction_rates(y)
    omega = y[5]
    drift = 2.0 * omega * (y[8] * sin_direction - y[7] * cos_direction) - omega * omega * across
    gain = C1 * (2.0 * along * math.sin(u2) - LEVER_ARM * rate / C2)
    out[0] = y[6] * LEVER_ARM * drift / gain if gain != 0.0 else math.nan
    out[1] = u2


def thrust_axis(x, u):
    """Angle [rad] of the thrust from the vertical: the attitude θ plus the gimbal angle u2. States (…, n) and controls (…, 2), numpy."""
    return x[..., 4] + u[..., 1]


TVR = LandingModel(
    name='tvr',
    state_names=('x', 'z', 'vx', 'vz', 'theta', 'omega', 'm'),
    state_units=('m', 'm', 'm/s', 'm/s', 'rad', 'rad/s', 'kg'),
    control_names=('u1', 'u2'),
    control_units=('1 (thrust / 44 kN)', 'rad (gimbal angle)'),
    control_lower=(0.0, -GIMBAL_MAX),
    control_upper=(U1_MAX, GIMBAL_MAX),
    target=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, float('nan')),
    initial_area_lower=(-10.0, 500.0, -0.5, -40.0, -1e-3, -1e-4, 8000.0),
    initial_area_upper=(10.0, 2000.0, 0.5, 0.0, 1e-3, 1e-4, 12000.0),
    position_indices=(0, 1),
    velocity_indices=(2, 3),
    angle_indices=(4,),
    altitude_index=1,
    parameters={**LANDER_PARAMETERS, 'lever_arm_m': LEVER_ARM_M, 'gimbal_max_rad': GIMBAL_MAX,
                'lever_arm_nondim': LEVER_ARM},
    dynamics=dynamics,
    optimal_control=optimal_control,
    augmented_rhs=augmented_rhs,
    rhs_with_control=rhs_with_control,
    switching_functions=switching_functions,
    n_switching=4,
    hamiltonian=hamiltonian,
    running_cost=running_cost,
    angular_rate_indices=(5,),
    state_scales=(LENGTH_M, LENGTH_M, SPEED_M_S, SPEED_M_S, 1.0, 1.0 / TIME_S, MASS_KG),
    time_scale_s=TIME_S,
    bang_bang_controls=(0,),  # u1: thrust on or off in the mass-optimal problem
    thrust_axis=thrust_axis,
    # near a vertical descent the mass-optimal thrust has a singular arc: a long low thrust with the gimbal at a limit
    singular_arc=SingularArcLaw(control_index=0, switching=singular_switching,
                                switching_rate=singular_switching_rate, control=singular_control),
    control_guess=(GRAVITY / C1, 0.0),  # hover at m = 1 (10 t), upright, gimbal centred
)
