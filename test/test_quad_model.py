"""QUAD: the hand-written costate equations and optimal control against automatic differentiation of H."""
import math

import numpy as np
import pytest
import torch

from lander_sim.models import get_model
from lander_sim.models import quad

MODEL = get_model('quad')
ALPHAS = (0.0, 0.3, 0.9)


def _torch_hamiltonian(y, u, alpha):
    """H = L + λ·f written again in torch, from the paper's printed Hamiltonian (with the 1/m of ERRATA.md)."""
    x, z, vx, vz, theta = y[:5]
    lx, lz, lvx, lvz, ltheta = y[5:]
    u1, u2 = u
    acc = quad.C1 * u1 / quad.MASS
    cost = (1 - alpha) * (quad.GAMMA1 * quad.C1 ** 2 * u1 ** 2 + quad.GAMMA2 * quad.C2 ** 2 * u2 ** 2) + alpha
    return (cost + lx * vx + lz * vz + lvx * acc * torch.sin(theta)
            + lvz * (acc * torch.cos(theta) - quad.GRAVITY) + ltheta * quad.C2 * u2)


def _random_points(rng, count):
    lower = np.array(MODEL.initial_area_lower)
    upper = np.array(MODEL.initial_area_upper)
    states = rng.uniform(lower, upper, size=(count, 5))
    costates = rng.normal(scale=20.0, size=(count, 5))
    return np.hstack((states, costates))


@pytest.mark.parametrize('alpha', ALPHAS)
def test_costate_equations_are_minus_dH_dx(alpha):
    rng = np.random.default_rng(7)
    for y in _random_points(rng, 50):
        u = np.empty(2)
        MODEL.optimal_control(y, alpha, u)
        y_t = torch.tensor(y, dtype=torch.float64, requires_grad=True)
        h = _torch_hamiltonian(y_t, torch.tensor(u, dtype=torch.float64), alpha)
        (grad,) = torch.autograd.grad(h, y_t)
        rhs = np.empty(10)
        MODEL.augmented_rhs(y, alpha, rhs)
        # ẋ = ∂H/∂λ and λ̇ = -∂H/∂x (u held at u*: the envelope theorem makes this exact)
        np.testing.assert_allclose(rhs[:5], grad.numpy()[5:], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(rhs[5:], -grad.numpy()[:5], rtol=1e-12, atol=1e-12)
        assert MODEL.hamiltonian(y, u, alpha) == pytest.approx(h.item(), rel=1e-12, abs=1e-9)


@pytest.mark.parametrize('alpha', ALPHAS)
def test_optimal_control_minimises_H_over_the_box(alpha):
    """u* satisfies the KKT conditions of min_u H on the box, with ∂H/∂u from autograd."""
    rng = np.random.default_rng(11)
    lower, upper = np.array(MODEL.control_lower), np.array(MODEL.control_upper)
    for y in _random_points(rng, 200):
        u = np.empty(2)
        MODEL.optimal_control(y, alpha, u)
        u_t = torch.tensor(u, dtype=torch.float64, requires_grad=True)
        (grad,) = torch.autograd.grad(_torch_hamiltonian(torch.tensor(y), u_t, alpha), u_t)
        for i in range(2):
            if lower[i] < u[i] < upper[i]:
                assert abs(grad[i].item()) < 1e-9
            elif u[i] == lower[i]:
                assert grad[i].item() >= -1e-9
            else:
                assert u[i] == upper[i] and grad[i].item() <= 1e-9
        # and no grid point of the box does better (H is convex in u for α < 1)
        grid = np.stack(np.meshgrid(np.linspace(lower[0], upper[0], 21), np.linspace(lower[1], upper[1], 21)),
                        axis=-1).reshape(-1, 2)
        best = min(MODEL.hamiltonian(y, g, alpha) for g in grid)
        assert MODEL.hamiltonian(y, u, alpha) <= best + 1e-9


def test_switching_functions_vanish_where_a_control_meets_its_bound():
    y = np.zeros(10)
    y[4] = 0.0
    # λvz chosen so that the unconstrained u1 equals the lower bound exactly: u1 = -λvz / (2 C1 m)
    y[8] = -2.0 * quad.C1 * quad.MASS * quad.U1_MIN
    out = np.empty(MODEL.n_switching)
    MODEL.switching_functions(y, 0.0, out)
    assert out[0] == pytest.approx(0.0, abs=1e-15)
    y[9] = -2.0 * quad.C2 * 1.0  # u2 = -λθ / (2 C2) = 1
    MODEL.switching_functions(y, 0.0, out)
    assert out[3] == pytest.approx(0.0, abs=1e-15)


def test_dynamics_of_hover_are_at_rest():
    hover = np.array([0.0, 1.0, 0.0, 0.0, 0.0])
    u = np.array([quad.MASS * quad.GRAVITY / quad.C1, 0.0])
    np.testing.assert_allclose(MODEL.state_derivative(hover, u), np.zeros(5), atol=1e-15)
    tilted = np.array([0.0, 1.0, 0.0, 0.0, math.pi / 6])
    acc = MODEL.state_derivative(tilted, np.array([1.0, 0.0]))
    assert acc[2] == pytest.approx(quad.C1 * 0.5) and acc[3] == pytest.approx(quad.C1 * math.cos(math.pi / 6) - 9.81)
