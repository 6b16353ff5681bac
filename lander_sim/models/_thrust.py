"""The thrust-fraction law and the propellant cost shared by the spacecraft models (SSC, RWSC, TVR).

All three have the non-dimensional running cost α (c1/c2) u1 + (1-α)(c1²/c2) u1² in the thrust fraction u1, and u1
enters the rest of H linearly, so ∂H/∂u1 = (c1/c2)(σ + 2(1-α) c1 u1), where σ = α + (c2/m) λv·t̂ - λm is the
switching function (t̂ the thrust direction chosen by the model's u2 law, λv·t̂ replaced by λ_aux·t̂ for TVR).
"""
from __future__ import annotations

from lander_sim.models.base import jitable


@jitable
def thrust_fraction(sigma, alpha, c1):
    """u1* ∈ [0, 1] from the switching function σ.

    α < 1: H is a convex parabola in u1, minimised by clip(-σ / (2(1-α) c1), 0, 1).
    α = 1 (mass-optimal): H is linear in u1, bang-bang u1 = 1 if σ < 0 else 0 (never divides by 1-α).
    """
    if alpha >= 1.0:
        if sigma < 0.0:
            return 1.0
        return 0.0
    return min(max(-sigma / (2.0 * (1.0 - alpha) * c1), 0.0), 1.0)


@jitable
def propellant_cost(u1, alpha, c1, c2):
    """The running cost's thrust part α (c1/c2) u1 + (1-α) (c1²/c2) u1² (non-dimensional)."""
    return alpha * (c1 / c2) * u1 + (1.0 - alpha) * (c1 * c1 / c2) * u1 * u1
