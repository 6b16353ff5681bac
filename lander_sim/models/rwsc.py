"""RWSC: a reaction-wheel spacecraft landing on the Moon (Sánchez-Sánchez & Izzo 2018, with ERRATA.md).

State x = (x, z, vx, vz, θ, m), in SI (m, m, m/s, m/s, rad, kg) outside and in model units inside the functions below
(1000 m, 1000 m, 100 m/s, 100 m/s, 1 rad, 10,000 kg; time 10 s). θ is the pitch from the vertical (the paper's tables
leave it out of the state; it belongs there). Controls u1 ∈ [0, 1] (thrust fraction of c1) and u2 ∈ [-1, 1] (pitch-rate
fraction of c3, driven by the reaction wheel). Free final time, free final mass, θ(t_f) = 0.

ṙ = v, v̇ = c1 u1/m i_θ + g, θ̇ = c3 u2, ṁ = -c1 u1/c2, with i_θ = (sin θ, cos θ), g = (0, -g).
Running cost (non-dimensional): L = α (c1/c2) u1 + (1-α) (c1²/c2) u1² + w c3² u2², w = 1/150.

H = L + λr·v + λv·(c1 u1/m i_θ + g) + λθ c3 u2 - λm c1 u1/c2, and i_τ = (cos θ, -sin θ) = d i_θ/dθ.
"""
from __future__ import annotations

import math

from lander_sim.models._thrust import propellant_cost, thrust_fraction
from lander_sim.models.base import LandingModel, jitable
from lander_sim.models.moon import (C1, C2, GRAVITY, LANDER_PARAMETERS, LENGTH_M, MASS_KG, SPEED_M_S,
                                     TIME_S)

C3_RAD_S = 0.0698  # maximum pitch rate
C3 = C3_RAD_S * TIME_S  # 0.698 rad per model unit of time
WHEEL_WEIGHT = 1.0 / 150.0  # w, weight of the reaction-wheel term w c3² u2²
U1_MAX = 1.0
U2_MAX = 1.0


@jitable
def dynamics(x, u, out):
    """dx/dt: ṙ = v, v̇ = c1 u1/m i_θ + g, θ̇ = c3 u2, ṁ = -c1 u1/c2."""
    thrust_acceleration = C1 * u[0] / x[5]
    theta = x[4]
    out[0] = x[2]
    out[1] = x[3]
    out[2] = thrust_acceleration * math.sin(theta)
    out[3] = thrust_acceleration * math.cos(theta) - GRAVITY
    out[4] = C3 * u[1]
    out[5] = -C1 * u[0] / C2


@jitable
def running_cost(u, alpha):
    """L(u) = α (c1/c2) u1 + (1-α) (c1²/c2) u1² + w c3² u2² (non-dimensional)."""
    return propellant_cost(u[0], alpha, C1, C2) + WHEEL_WEIGHT * C3 * C3 * u[1] * u[1]


@jitable
def hamiltonian(y, u, alpha):
    """H(x, λ, u) = L(u) + λ·f(x, u); y = (x, z, vx, vz, θ, m, λx, λz, λvx, λvz, λθ, λm)."""
    thrust_acceleration = C1 * u[0] / y[5]
    theta = y[4]
    return (running_cost(u, alpha)
            + y[6] * y[2] + y[7] * y[3]
            + y[8] * thrust_acceleration * math.sin(theta)
            + y[9] * (thrust_acceleration * math.cos(theta) - GRAVITY)
            + y[10] * C3 * u[1]
            - y[11] * C1 * u[0] / C2)


@jitable
def thrust_switching(y, alpha):
    """σ = (c2/c1) ∂H/∂u1 at u1 = 0 = α + (c2/m) λv·i_θ - λm."""
    theta = y[4]
    return alpha + C2 * (y[8] * math.sin(theta) + y[9] * math.cos(theta)) / y[5] - y[11]


@jitable
def pitch_rate(y):
    """Unconstrained u2 from ∂H/∂u2 = λθ c3 + 2 w c3² u2 = 0: u2 = -λθ / (2 w c3)."""
    return -y[10] / (2.0 * WHEEL_WEIGHT * C3)


@jitable
def optimal_control(y, alpha, out):
    """u* = argmin of H over the box (H is separable in u1 and u2): clipped stationary u2, u1 by the thrust law."""
    out[0] = thrust_fraction(thrust_switching(y, alpha), alpha, C1)
    out[1] = min(max(pitch_rate(y), -U2_MAX), U2_MAX)


@jitable
def switching_functions(y, alpha, out):
    """Zero where a control meets a bound: the unconstrained u1 at 0 and 1, the unconstrained u2 at -1 and +1.

    The u2 ones are scaled by 2 w c3 > 0 (no division): 2 w c3 - λθ ∝ u2 + 1 and -(λθ + 2 w c3) ∝ u2 - 1.
    """
    sigma = thrust_switching(y, alpha)
    out[0] = sigma
    out[1] = sigma + 2.0 * (1.0 - alpha) * C1
    out[2] = 2.0 * WHEEL_WEIGHT * C3 * U2_MAX - y[10]
    out[3] = -(y[10] + 2.0 * WHEEL_WEIGHT * C3 * U2_MAX)


@jitable
def rhs_with_control(y, u, alpha, out):
    """d(x, λ)/dt at a given control u: ẋ = ∂H/∂λ and λ̇ = -∂H/∂x with u fixed.

    λ̇r = 0, λ̇v = -λr, λ̇θ = -∂H/∂θ = -(c1 u1/m) λv·i_τ, λ̇m = -∂H/∂m = (c1 u1/m²) λv·i_θ.
    """
    theta = y[4]
    sin_theta = math.sin(theta)
    cos_theta = math.cos(theta)
    mass = y[5]
    thrust_acceleration = C1 * u[0] / mass
    out[0] = y[2]
    out[1] = y[3]
    out[2] = thrust_acceleration * sin_theta
    out[3] = thrust_acceleration * cos_theta - GRAVITY
    out[4] = C3 * u[1]
    out[5] = -C1 * u[0] / C2
    out[6] = 0.0
    out[7] = 0.0
    out[8] = -y[6]
    out[9] = -y[7]
    out[10] = -thrust_acceleration * (y[8] * cos_theta - y[9] * sin_theta)
    out[11] = thrust_acceleration / mass * (y[8] * sin_theta + y[9] * cos_theta)


@jitable
def augmented_rhs(y, alpha, out):
    """d(x, λ)/dt under u = u*(x, λ, α)."""
    u = (thrust_fraction(thrust_switching(y, alpha), alpha, C1), min(max(pitch_rate(y), -U2_MAX), U2_MAX))
    rhs_with_control(y, u, alpha, out)


def thrust_axis(x, u):
    """Angle [rad] of the thrust from the vertical: the attitude θ (the thrust is along the body axis). States (…, n) and controls (…, 2), numpy."""
    return x[..., 4]


RWSC = LandingModel(
    name='rwsc',
    state_names=('x', 'z', 'vx', 'vz', 'theta', 'm'),
    state_units=('m', 'm', 'm/s', 'm/s', 'rad', 'kg'),
    control_names=('u1', 'u2'),
    control_units=('1 (thrust / 44 kN)', '1 (pitch rate / 0.0698 rad/s)'),
    control_lower=(0.0, -U2_MAX),
    control_upper=(U1_MAX, U2_MAX),
    target=(0.0, 0.0, 0.0, 0.0, 0.0, float('nan')),
    initial_area_lower=(-200.0, 500.0, -10.0, -30.0, -math.pi / 20, 8000.0),
    initial_area_upper=(200.0, 2000.0, 10.0, 10.0, math.pi / 20, 12000.0),
    position_indices=(0, 1),
    velocity_indices=(2, 3),
    angle_indices=(4,),
    altitude_index=1,
    parameters={**LANDER_PARAMETERS, 'c3_rad_s': C3_RAD_S, 'wheel_weight': WHEEL_WEIGHT, 'c3_nondim': C3},
    dynamics=dynamics,
    optimal_control=optimal_control,
    augmented_rhs=augmented_rhs,
    rhs_with_control=rhs_with_control,
    switching_functions=switching_functions,
    n_switching=4,
    hamiltonian=hamiltonian,
    running_cost=running_cost,
    state_scales=(LENGTH_M, LENGTH_M, SPEED_M_S, SPEED_M_S, 1.0, MASS_KG),
    time_scale_s=TIME_S,
    bang_bang_controls=(0,),  # u1: thrust on or off in the mass-optimal problem
    thrust_axis=thrust_axis,
    control_guess=(GRAVITY / C1, 0.0),  # hover at m = 1 (10 t), upright
)
