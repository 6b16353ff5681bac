"""SSC: a simple spacecraft (mass-varying point mass) landing on the Moon (Sánchez-Sánchez & Izzo 2018, with ERRATA.md).

State x = (x, z, vx, vz, m), in SI (m, m, m/s, m/s, kg) outside and in model units inside the functions below
(1000 m, 1000 m, 100 m/s, 100 m/s, 10,000 kg; time 10 s). Controls u1 ∈ [0, 1] (thrust fraction of c1) and
u2 ∈ [-π, π] (thrust direction from the vertical, rad: the pitch is steered freely). Free final time, free final mass.

ṙ = v, v̇ = c1 u1/m i_θ + g, ṁ = -c1 u1/c2, with i_θ = (sin u2, cos u2), g = (0, -g).
Running cost (non-dimensional, γ1 = 1): L = α (c1/c2) u1 + (1-α) (c1²/c2) u1².

H = L + λr·v + λv·(c1 u1/m i_θ + g) - λm c1 u1/c2.
"""
from __future__ import annotations

import math

from lander_sim.models._thrust import propellant_cost, thrust_fraction
from lander_sim.models.base import LandingModel, jitable
from lander_sim.models.moon import (C1, C2, GRAVITY, LANDER_PARAMETERS, LENGTH_M, MASS_KG, SPEED_M_S,
                                     TIME_S)

U1_MAX = 1.0
U2_MAX = math.pi


@jitable
def dynamics(x, u, out):
    """dx/dt: ṙ = v, v̇ = c1 u1/m i_θ + g, ṁ = -c1 u1/c2, with i_θ = (sin u2, cos u2)."""
    thrust_acceleration = C1 * u[0] / x[4]
    out[0] = x[2]
    out[1] = x[3]
    out[2] = thrust_acceleration * math.sin(u[1])
    out[3] = thrust_acceleration * math.cos(u[1]) - GRAVITY
    out[4] = -C1 * u[0] / C2


@jitable
def running_cost(u, alpha):
    """L(u) = α (c1/c2) u1 + (1-α) (c1²/c2) u1² (non-dimensional)."""
    return propellant_cost(u[0], alpha, C1, C2)


@jitable
def hamiltonian(y, u, alpha):
    """H(x, λ, u) = L(u) + λ·f(x, u); y = (x, z, vx, vz, m, λx, λz, λvx, λvz, λm)."""
    thrust_acceleration = C1 * u[0] / y[4]
    return (running_cost(u, alpha)
            + y[5] * y[2] + y[6] * y[3]
            + y[7] * thrust_acceleration * math.sin(u[1])
            + y[8] * (thrust_acceleration * math.cos(u[1]) - GRAVITY)
            - y[9] * C1 * u[0] / C2)


@jitable
def thrust_direction(y, alpha):
    """u2* and the switching function σ of u1.

    i_θ* = -λv/|λv| minimises λv·i_θ, so u2* = atan2(-λvx, -λvz) and λv·i_θ* = -|λv|;
    σ = (c2/c1) ∂H/∂u1 at u1 = 0 = α - (c2/m)|λv| - λm.
    """
    norm = math.sqrt(y[7] * y[7] + y[8] * y[8])
    return math.atan2(-y[7], -y[8]), alpha - C2 * norm / y[4] - y[9]


@jitable
def optimal_control(y, alpha, out):
    """u* = argmin of H over the box: u2 along -λv, u1 by the clip (α < 1) or bang-bang (α = 1) law."""
    u2, sigma = thrust_direction(y, alpha)
    out[0] = thrust_fraction(sigma, alpha, C1)
    out[1] = u2


@jitable
def switching_functions(y, alpha, out):
    """Zero where the unconstrained u1 = -σ / (2(1-α) c1) meets 0 (σ) and 1 (σ + 2(1-α) c1); both are σ at α = 1."""
    u2, sigma = thrust_direction(y, alpha)
    out[0] = sigma
    out[1] = sigma + 2.0 * (1.0 - alpha) * C1


@jitable
def rhs_with_control(y, u, alpha, out):
    """d(x, λ)/dt at a given control u: ẋ = ∂H/∂λ, λ̇r = 0, λ̇v = -λr, λ̇m = -∂H/∂m = (c1 u1/m²) λv·i_θ."""
    sin_u2 = math.sin(u[1])
    cos_u2 = math.cos(u[1])
    mass = y[4]
    thrust_acceleration = C1 * u[0] / mass
    out[0] = y[2]
    out[1] = y[3]
    out[2] = thrust_acceleration * sin_u2
    out[3] = thrust_acceleration * cos_u2 - GRAVITY
    out[4] = -C1 * u[0] / C2
    out[5] = 0.0
    out[6] = 0.0
    out[7] = -y[5]
    out[8] = -y[6]
    out[9] = thrust_acceleration / mass * (y[7] * sin_u2 + y[8] * cos_u2)


@jitable
def augmented_rhs(y, alpha, out):
    """d(x, λ)/dt under u = u*(x, λ, α) (then λ̇m = -(c1 u1/m²)|λv|)."""
    u2, sigma = thrust_direction(y, alpha)
    u = (thrust_fraction(sigma, alpha, C1), u2)
    rhs_with_control(y, u, alpha, out)


def thrust_axis(x, u):
    """Angle [rad] of the thrust from the vertical: the thrust angle u2 itself. States (…, n) and controls
    (…, 2), numpy."""
    return u[..., 1]


SSC = LandingModel(
    name='ssc',
    state_names=('x', 'z', 'vx', 'vz', 'm'),
    state_units=('m', 'm', 'm/s', 'm/s', 'kg'),
    control_names=('u1', 'u2'),
    control_units=('1 (thrust / 44 kN)', 'rad (thrust direction from the vertical)'),
    control_lower=(0.0, -U2_MAX),
    control_upper=(U1_MAX, U2_MAX),
    target=(0.0, 0.0, 0.0, 0.0, float('nan')),
    initial_area_lower=(-200.0, 500.0, -10.0, -30.0, 8000.0),
    initial_area_upper=(200.0, 2000.0, 10.0, 10.0, 12000.0),
    position_indices=(0, 1),
    velocity_indices=(2, 3),
    angle_indices=(),
    altitude_index=1,
    parameters={**LANDER_PARAMETERS},
    dynamics=dynamics,
    optimal_control=optimal_control,
    augmented_rhs=augmented_rhs,
    rhs_with_control=rhs_with_control,
    switching_functions=switching_functions,
    n_switching=2,
    hamiltonian=hamiltonian,
    running_cost=running_cost,
    state_scales=(LENGTH_M, LENGTH_M, SPEED_M_S, SPEED_M_S, MASS_KG),
    time_scale_s=TIME_S,
    bang_bang_controls=(0,),  # u1: thrust on or off in the mass-optimal problem
    thrust_axis=thrust_axis,
    control_guess=(GRAVITY / C1, 0.0),  # hover at m = 1 (10 t)
)
