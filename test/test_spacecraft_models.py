"""SSC, RWSC, TVR: costate equations, optimal control and switching against autograd of H, and the SI scaling."""
import math
import types

import numba
import numpy as np
import pytest
import torch

from lander_sim.models import get_model
from lander_sim.models import rwsc, ssc, tvr

NAMES = ('ssc', 'rwsc', 'tvr')
MODULES = {'ssc': ssc, 'rwsc': rwsc, 'tvr': tvr}
ALPHAS = (0.0, 0.5, 1.0)


# --- H written again in torch, from the formulas (non-dimensional constants from the modules) -------------------

def _h_ssc(y, u1, u2, alpha):
    x, z, vx, vz, m = y[:5]
    lx, lz, lvx, lvz, lm = y[5:]
    c1, c2, g = ssc.C1, ssc.C2, ssc.GRAVITY
    cost = alpha * (c1 / c2) * u1 + (1 - alpha) * (c1 ** 2 / c2) * u1 ** 2
    acc = c1 * u1 / m
    return (cost + lx * vx + lz * vz + lvx * acc * torch.sin(u2) + lvz * (acc * torch.cos(u2) - g)
            - lm * c1 * u1 / c2)


def _h_rwsc(y, u1, u2, alpha):
    x, z, vx, vz, theta, m = y[:6]
    lx, lz, lvx, lvz, ltheta, lm = y[6:]
    c1, c2, c3, g, w = rwsc.C1, rwsc.C2, rwsc.C3, rwsc.GRAVITY, rwsc.WHEEL_WEIGHT
    cost = alpha * (c1 / c2) * u1 + (1 - alpha) * (c1 ** 2 / c2) * u1 ** 2 + w * c3 ** 2 * u2 ** 2
    acc = c1 * u1 / m
    return (cost + lx * vx + lz * vz + lvx * acc * torch.sin(theta) + lvz * (acc * torch.cos(theta) - g)
            + ltheta * c3 * u2 - lm * c1 * u1 / c2)


def _h_tvr(y, u1, u2, alpha):
    """The torque is written with the full dot product t̂·i_τ, so autograd sees its θ-dependence (none) itself."""
    x, z, vx, vz, theta, omega, m = y[:7]
    lx, lz, lvx, lvz, ltheta, lomega, lm = y[7:]
    c1, c2, g, r = tvr.C1, tvr.C2, tvr.GRAVITY, tvr.LEVER_ARM
    cost = alpha * (c1 / c2) * u1 + (1 - alpha) * (c1 ** 2 / c2) * u1 ** 2
    acc = c1 * u1 / m
    t_x, t_z = torch.sin(theta + u2), torch.cos(theta + u2)
    tau_x, tau_z = torch.cos(theta), -torch.sin(theta)
    return (cost + lx * vx + lz * vz + lvx * acc * t_x + lvz * (acc * t_z - g) + ltheta * omega
            - lomega * acc / r * (t_x * tau_x + t_z * tau_z) - lm * c1 * u1 / c2)


TORCH_H = {'ssc': _h_ssc, 'rwsc': _h_rwsc, 'tvr': _h_tvr}


def _random_points(model, rng, count):
    """States uniform in A (model units); costates N(0, 1) times log-uniform factors so every regime of u* occurs."""
    n = model.n_state
    states = model.to_model_units(rng.uniform(model.initial_area_lower, model.initial_area_upper, size=(count, n)))
    costates = rng.normal(size=(count, n)) * 10.0 ** rng.uniform(-3.0, 0.5, size=(count, n))
    costates[:, model.state_names.index('m')] = rng.uniform(-0.5, 2.0, size=count)
    return np.hstack((states, costates))


def _optimal_control(model, y, alpha):
    u = np.empty(model.n_control)
    model.optimal_control(y, alpha, u)
    return u


def _switching(model, y, alpha):
    out = np.empty(model.n_switching)
    model.switching_functions(y, alpha, out)
    return out


def _tensor(value, grad=False):
    return torch.tensor(value, dtype=torch.float64, requires_grad=grad)


# --- 1. the augmented right-hand side is (∂H/∂λ, -∂H/∂x), and hamiltonian is H --------------------------------

@pytest.mark.parametrize('alpha', ALPHAS)
@pytest.mark.parametrize('name', NAMES)
def test_augmented_rhs_is_the_hamiltonian_flow(name, alpha):
    model = get_model(name)
    n = model.n_state
    rng = np.random.default_rng(3)
    for y in _random_points(model, rng, 40):
        u = _optimal_control(model, y, alpha)
        y_t = _tensor(y, grad=True)
        h = TORCH_H[name](y_t, _tensor(u[0]), _tensor(u[1]), alpha)
        (grad,) = torch.autograd.grad(h, y_t)
        rhs = np.empty(2 * n)
        model.augmented_rhs(y, alpha, rhs)
        # ẋ = ∂H/∂λ and λ̇ = -∂H/∂x with u held at u* (envelope theorem)
        np.testing.assert_allclose(rhs[:n], grad.numpy()[n:], rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(rhs[n:], -grad.numpy()[:n], rtol=1e-10, atol=1e-10)
        assert model.hamiltonian(y, u, alpha) == pytest.approx(h.item(), rel=1e-10, abs=1e-10)
        xdot = np.empty(n)
        model.dynamics(y[:n], u, xdot)
        np.testing.assert_array_equal(xdot, rhs[:n])
        at_u_star = np.empty(2 * n)
        model.rhs_with_control(y, u, alpha, at_u_star)
        np.testing.assert_array_equal(at_u_star, rhs)


@pytest.mark.parametrize('name', NAMES)
def test_rhs_with_control_is_the_flow_at_any_control(name):
    """At a fixed control in the box (not u*), ẋ = ∂H/∂λ and λ̇ = -∂H/∂x hold without the envelope theorem."""
    model = get_model(name)
    n = model.n_state
    rng = np.random.default_rng(13)
    for y in _random_points(model, rng, 20):
        u = rng.uniform(model.control_lower, model.control_upper)
        alpha = rng.choice(ALPHAS)
        y_t = _tensor(y, grad=True)
        (grad,) = torch.autograd.grad(TORCH_H[name](y_t, _tensor(u[0]), _tensor(u[1]), alpha), y_t)
        rhs = np.empty(2 * n)
        model.rhs_with_control(y, u, alpha, rhs)
        np.testing.assert_allclose(rhs[:n], grad.numpy()[n:], rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(rhs[n:], -grad.numpy()[:n], rtol=1e-10, atol=1e-10)


# --- 2. optimal_control minimises H over the control box --------------------------------------------------------

GRID = {'ssc': (41, 145), 'rwsc': (41, 81), 'tvr': (41, 81)}


@pytest.mark.parametrize('alpha', ALPHAS)
@pytest.mark.parametrize('name', NAMES)
def test_optimal_control_minimises_H_over_the_box(name, alpha):
    model = get_model(name)
    lower, upper = np.array(model.control_lower), np.array(model.control_upper)
    grid_u1, grid_u2 = torch.meshgrid(torch.linspace(lower[0], upper[0], GRID[name][0], dtype=torch.float64),
                                      torch.linspace(lower[1], upper[1], GRID[name][1], dtype=torch.float64),
                                      indexing='ij')
    rng = np.random.default_rng(11)
    regimes = set()
    for y in _random_points(model, rng, 60):
        u = _optimal_control(model, y, alpha)
        assert np.all(u >= lower) and np.all(u <= upper)
        regimes.add('u1=0' if u[0] == 0.0 else 'u1=1' if u[0] == 1.0 else 'u1 inside')
        if name != 'ssc':
            regimes.add('u2 inside' if lower[1] < u[1] < upper[1] else 'u2 at a bound')
        y_t = _tensor(y)
        h_star = model.hamiltonian(y, u, alpha)
        with torch.no_grad():
            best = TORCH_H[name](y_t, grid_u1, grid_u2, alpha).min().item()
        assert h_star <= best + 1e-9
        # KKT with ∂H/∂u from autograd: zero inside the box, pointing outwards at a bound
        u_t = _tensor(u, grad=True)
        grad = torch.autograd.grad(TORCH_H[name](y_t, u_t[0], u_t[1], alpha), u_t)[0].numpy()
        for i in range(2):
            if lower[i] < u[i] < upper[i] or (name == 'ssc' and i == 1):  # SSC's u2 is an angle: never a kink
                assert abs(grad[i]) < 1e-9
            elif u[i] == lower[i]:
                assert grad[i] >= -1e-9
            else:
                assert u[i] == upper[i] and grad[i] <= 1e-9
    expected = {'u1=0', 'u1=1'} | ({'u1 inside'} if alpha < 1.0 else set())
    if name != 'ssc':
        expected |= {'u2 inside', 'u2 at a bound'}
    assert regimes == expected


# --- 3. switching functions ---------------------------------------------------------------------------------------

def _sigma_zero_costate(name, y, alpha, target):
    """λm for which σ = target (σ is affine in λm with slope -1, and u2* does not depend on λm)."""
    model = get_model(name)
    probe = y.copy()
    probe[-1] = 0.0
    sigma_at_zero = _switching(model, probe, alpha)[0]
    return sigma_at_zero - target


@pytest.mark.parametrize('alpha', ALPHAS)
@pytest.mark.parametrize('name', NAMES)
def test_thrust_switching_functions_vanish_where_u1_meets_its_bounds(name, alpha):
    model = get_model(name)
    c1 = MODULES[name].C1
    eps = 1e-6
    for y in _random_points(model, np.random.default_rng(5), 5):
        # σ = 0: the unconstrained u1 is 0
        y[-1] = _sigma_zero_costate(name, y, alpha, 0.0)
        s = _switching(model, y, alpha)
        assert s[0] == pytest.approx(0.0, abs=1e-12)
        assert _optimal_control(model, y, alpha)[0] == pytest.approx(0.0, abs=1e-12)
        below, above = y.copy(), y.copy()
        below[-1] -= eps  # σ = +ε: no thrust
        above[-1] += eps  # σ = -ε: some thrust
        assert _switching(model, below, alpha)[0] > 0.0 > _switching(model, above, alpha)[0]
        assert _optimal_control(model, below, alpha)[0] == 0.0
        assert _optimal_control(model, above, alpha)[0] > 0.0
        # σ = -2(1-α) c1: the unconstrained u1 is 1 (the same switch at α = 1)
        y[-1] = _sigma_zero_costate(name, y, alpha, -2.0 * (1.0 - alpha) * c1)
        s = _switching(model, y, alpha)
        assert s[1] == pytest.approx(0.0, abs=1e-12)
        below, above = y.copy(), y.copy()
        below[-1] -= eps
        above[-1] += eps
        assert _switching(model, below, alpha)[1] > 0.0 > _switching(model, above, alpha)[1]
        assert _optimal_control(model, above, alpha)[0] == 1.0
        assert _optimal_control(model, below, alpha)[0] < 1.0
        if alpha == 1.0:
            assert _optimal_control(model, below, alpha)[0] == 0.0
            np.testing.assert_array_equal(s[0], s[1])


@pytest.mark.parametrize('alpha', (0.0, 1.0))
def test_rwsc_switching_functions_vanish_where_u2_meets_its_bounds(alpha):
    model = get_model('rwsc')
    y = _random_points(model, np.random.default_rng(8), 1)[0]
    kink = 2.0 * rwsc.WHEEL_WEIGHT * rwsc.C3  # |λθ| at which the unconstrained u2 = -λθ / (2 w c3) is ±1
    for sign, index in ((-1.0, 3), (1.0, 2)):  # λθ = -kink: u2 = +1 (out[3]); λθ = +kink: u2 = -1 (out[2])
        y[10] = sign * kink
        assert _switching(model, y, alpha)[index] == pytest.approx(0.0, abs=1e-15)
        assert _optimal_control(model, y, alpha)[1] == pytest.approx(-sign, abs=1e-12)
        inner, outer = y.copy(), y.copy()
        inner[10] -= sign * 1e-6
        outer[10] += sign * 1e-6
        assert _switching(model, inner, alpha)[index] * _switching(model, outer, alpha)[index] < 0.0
        assert abs(_optimal_control(model, inner, alpha)[1]) < 1.0
        assert _optimal_control(model, outer, alpha)[1] == -sign


def _tvr_costate_with_direction(y, angle, k=0.02):
    """λv such that λ_aux = λv - (λω/R) i_τ = -k i_{θ+angle}: the unconstrained best t̂* is at θ + angle."""
    theta = y[4]
    y = y.copy()
    y[9] = -k * math.sin(theta + angle) + y[12] / tvr.LEVER_ARM * math.cos(theta)
    y[10] = -k * math.cos(theta + angle) - y[12] / tvr.LEVER_ARM * math.sin(theta)
    return y


@pytest.mark.parametrize('alpha', (0.0, 1.0))
def test_tvr_switching_functions_vanish_where_the_gimbal_meets_its_bounds(alpha):
    model = get_model('tvr')
    phi = tvr.GIMBAL_MAX
    y = _random_points(model, np.random.default_rng(9), 1)[0]
    for sign, index in ((1.0, 3), (-1.0, 2)):
        at = _tvr_costate_with_direction(y, sign * phi)
        assert _switching(model, at, alpha)[index] == pytest.approx(0.0, abs=1e-12)
        assert _optimal_control(model, at, alpha)[1] == pytest.approx(sign * phi, abs=1e-12)
        inner = _tvr_costate_with_direction(y, sign * (phi - 1e-6))
        outer = _tvr_costate_with_direction(y, sign * (phi + 1e-6))
        assert _switching(model, inner, alpha)[index] * _switching(model, outer, alpha)[index] < 0.0
        assert _optimal_control(model, inner, alpha)[1] == pytest.approx(sign * (phi - 1e-6), abs=1e-12)
        assert _optimal_control(model, outer, alpha)[1] == sign * phi


# --- 4. SI scaling -------------------------------------------------------------------------------------------------

G_SI, C1_SI, C2_SI = 1.6229, 44000.0, 311.0 * 9.81


def _f_si(name, x, u):
    """dx/dt in SI from the SI equations (m, m/s, m/s², rad/s, rad/s², kg/s)."""
    u1, u2 = u
    mass = x[-1]
    acc = C1_SI * u1 / mass
    mdot = -C1_SI * u1 / C2_SI
    if name == 'ssc':
        return np.array([x[2], x[3], acc * math.sin(u2), acc * math.cos(u2) - G_SI, mdot])
    if name == 'rwsc':
        return np.array([x[2], x[3], acc * math.sin(x[4]), acc * math.cos(x[4]) - G_SI, 0.0698 * u2, mdot])
    return np.array([x[2], x[3], acc * math.sin(x[4] + u2), acc * math.cos(x[4] + u2) - G_SI, x[5],
                     -C1_SI * u1 / (mass * 300.0) * math.sin(u2), mdot])


CONTROLS = {'ssc': (0.7, 0.3), 'rwsc': (0.6, -0.4), 'tvr': (0.8, math.radians(7.0))}


@pytest.mark.parametrize('name', NAMES)
def test_state_derivative_in_si(name):
    model = get_model(name)
    x = np.random.default_rng(2).uniform(model.initial_area_lower, model.initial_area_upper)
    u = np.array(CONTROLS[name])
    expected = _f_si(name, x, u)
    np.testing.assert_allclose(model.state_derivative(x, u), expected, rtol=1e-12, atol=1e-15)

    # finite difference of the model-unit flow, read in SI seconds: checks time_scale_s and state_scales together
    def flow(x_model, h):
        def f(state):
            out = np.empty(model.n_state)
            model.dynamics(state, u, out)
            return out
        k1 = f(x_model)
        k2 = f(x_model + 0.5 * h * k1)
        k3 = f(x_model + 0.5 * h * k2)
        k4 = f(x_model + h * k3)
        return x_model + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)

    h_si = 1e-3  # s
    h_model = h_si / model.time_scale_s
    x_model = model.to_model_units(x)
    forward, backward = model.to_si(flow(x_model, h_model)), model.to_si(flow(x_model, -h_model))
    np.testing.assert_allclose((forward - backward) / (2.0 * h_si), expected, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize('name', NAMES)
def test_hover_guess_holds_ten_tonnes(name):
    model = get_model(name)
    x = np.zeros(model.n_state)
    x[1], x[-1] = 1000.0, 10000.0
    xdot = model.state_derivative(x, np.array(model.control_guess))
    np.testing.assert_allclose(xdot[:-1], 0.0, atol=1e-12)


# --- 5. constants ---------------------------------------------------------------------------------------------------

@pytest.mark.parametrize('name', NAMES)
def test_constants_and_thrust_to_weight(name):
    module, model = MODULES[name], get_model(name)
    assert module.C1 == pytest.approx(0.44, rel=1e-14)
    assert module.C2 == pytest.approx(30.5091, rel=1e-14)
    assert module.GRAVITY == pytest.approx(0.16229, rel=1e-14)
    assert model.parameters['c1_N'] == 44000.0 and model.parameters['gravity_m_s2'] == 1.6229
    for mass_kg, ratio in ((12000.0, 2.26), (8000.0, 3.39)):
        assert model.parameters['c1_N'] / (mass_kg * model.parameters['gravity_m_s2']) == pytest.approx(ratio, abs=0.01)
        assert module.C1 / (mass_kg / 10000.0 * module.GRAVITY) == pytest.approx(ratio, abs=0.01)
    assert model.time_scale_s == 10.0
    assert model.free_final_indices == (model.n_state - 1,)
    assert model.state_names[-1] == 'm' and model.state_units[-1] == 'kg'
    assert model.n_control == 2 and model.control_lower[0] == 0.0 and model.control_upper[0] == 1.0


def test_model_specific_constants():
    assert rwsc.C3 == pytest.approx(0.698, rel=1e-14)
    assert tvr.LEVER_ARM == pytest.approx(0.3, rel=1e-14)
    assert tvr.GIMBAL_MAX == pytest.approx(math.radians(10.0), rel=1e-14)
    assert get_model('ssc').n_state == 5 and get_model('rwsc').n_state == 6 and get_model('tvr').n_state == 7
    assert get_model('tvr').scales[5] == pytest.approx(0.1) and get_model('tvr').angular_rate_indices == (5,)


# --- 6. numba and CasADi -------------------------------------------------------------------------------------------

@pytest.mark.parametrize('name', NAMES)
def test_numba_compiles_every_function(name):
    model = get_model(name)
    n = model.n_state
    points = _random_points(model, np.random.default_rng(4), 3)
    jitted = {field: numba.njit(getattr(model, field)) for field in
              ('dynamics', 'running_cost', 'hamiltonian', 'optimal_control', 'switching_functions', 'augmented_rhs',
               'rhs_with_control')}
    for y in points:
        for alpha in ALPHAS:
            for field, size in (('augmented_rhs', 2 * n), ('optimal_control', 2),
                                ('switching_functions', model.n_switching)):
                compiled, python = np.empty(size), np.empty(size)
                jitted[field](y, alpha, compiled)
                getattr(model, field)(y, alpha, python)
                np.testing.assert_allclose(compiled, python, rtol=1e-13, atol=1e-13)
            u = _optimal_control(model, y, alpha)
            compiled, python = np.empty(2 * n), np.empty(2 * n)
            jitted['rhs_with_control'](y, u, alpha, compiled)
            model.rhs_with_control(y, u, alpha, python)
            np.testing.assert_allclose(compiled, python, rtol=1e-13, atol=1e-13)
            assert jitted['hamiltonian'](y, u, alpha) == pytest.approx(model.hamiltonian(y, u, alpha), rel=1e-13)
            assert jitted['running_cost'](u, alpha) == pytest.approx(model.running_cost(u, alpha), rel=1e-13)
        compiled, python = np.empty(n), np.empty(n)
        jitted['dynamics'](y[:n], u, compiled)
        model.dynamics(y[:n], u, python)
        np.testing.assert_allclose(compiled, python, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize('name', NAMES)
def test_dynamics_and_running_cost_run_on_casadi_symbols(name):
    """Both are re-bound to CasADi by swapping their global ``math``: only sin/cos/sqrt/atan2/pi and no branches."""
    ca = pytest.importorskip('casadi')
    model = get_model(name)
    n = model.n_state
    symbolic_math = types.SimpleNamespace(sin=ca.sin, cos=ca.cos, sqrt=ca.sqrt, atan2=ca.atan2, pi=math.pi)

    def twin(function):
        source = getattr(function, 'py_func', function)
        namespace = dict(source.__globals__, math=symbolic_math)
        return types.FunctionType(source.__code__, namespace, source.__name__, source.__defaults__,
                                  source.__closure__)

    x, u, alpha = ca.SX.sym('x', n), ca.SX.sym('u', 2), ca.SX.sym('alpha')
    out = [None] * n
    twin(model.dynamics)([x[i] for i in range(n)], [u[0], u[1]], out)
    f = ca.Function('f', [x, u], [ca.vertcat(*out), ca.jacobian(ca.vertcat(*out), ca.vertcat(x, u))])
    cost = twin(model.running_cost)([u[0], u[1]], alpha)
    running = ca.Function('L', [u, alpha], [cost, ca.gradient(cost, u)])
    point = model.to_model_units(np.random.default_rng(6).uniform(model.initial_area_lower, model.initial_area_upper))
    control = np.array(CONTROLS[name])
    expected = np.empty(n)
    model.dynamics(point, control, expected)
    value, jacobian = f(point, control)
    np.testing.assert_allclose(np.array(value).ravel(), expected, rtol=1e-14, atol=1e-15)
    assert np.all(np.isfinite(np.array(jacobian)))
    assert float(running(control, 0.5)[0]) == pytest.approx(model.running_cost(control, 0.5), rel=1e-14)


# --- 7. TVR: with the gimbal at its bound, u1 uses λ_aux·t̂ of the actual t̂ --------------------------------------

@pytest.mark.parametrize('alpha', (0.5, 1.0))
@pytest.mark.parametrize('angle_deg', (60.0, -35.0, 150.0))
def test_tvr_thrust_uses_the_gimbal_limited_direction(alpha, angle_deg):
    model = get_model('tvr')
    y = _random_points(model, np.random.default_rng(12), 1)[0]
    k = 0.02
    y = _tvr_costate_with_direction(y, math.radians(angle_deg), k)  # t̂* far outside the gimbal cone
    mass = y[6]
    aligned = -k * math.cos(math.radians(angle_deg) - math.copysign(tvr.GIMBAL_MAX, angle_deg))  # λ_aux·t̂
    if alpha < 1.0:  # λm that puts the true optimum at u1 = 0.5 (interior)
        y[13] = alpha + tvr.C2 * aligned / mass + 0.5 * 2.0 * (1.0 - alpha) * tvr.C1
    else:  # λm between the true switch (σ > 0: coast) and the one -|λ_aux| would give (σ < 0: full thrust)
        y[13] = alpha + tvr.C2 * (aligned - 0.5 * (k + aligned)) / mass
    u = _optimal_control(model, y, alpha)
    assert u[1] == math.copysign(tvr.GIMBAL_MAX, angle_deg)
    # brute force over u1 at that u2
    grid = torch.linspace(0.0, 1.0, 100001, dtype=torch.float64)
    with torch.no_grad():
        h = _h_tvr(_tensor(y), grid, _tensor(u[1]), alpha)
    u1_brute = grid[torch.argmin(h)].item()
    assert u[0] == pytest.approx(u1_brute, abs=2e-5)
    # and the law with -|λ_aux| in place of λ_aux·t̂ would give a clearly different u1
    sigma_wrong = alpha - tvr.C2 * k / mass - y[13]
    u1_wrong = 1.0 if (alpha == 1.0 and sigma_wrong < 0) else (
        0.0 if alpha == 1.0 else min(max(-sigma_wrong / (2 * (1 - alpha) * tvr.C1), 0.0), 1.0))
    assert abs(u1_wrong - u1_brute) > 0.05
    if alpha < 1.0:
        assert u[0] == pytest.approx(0.5, abs=1e-12)
    else:
        assert u[0] == 0.0 and u1_wrong == 1.0


# --- 8. TVR: the singular-arc law (σ, σ̇ and the singular thrust) against autograd of H -----------------------------

def _tvr_flow(y_t, u1, u2):
    """(∂H/∂λ, -∂H/∂x) of the torch H at a fixed control, differentiable in y."""
    h = _h_tvr(y_t, u1, u2, 1.0)
    (grad,) = torch.autograd.grad(h, y_t, create_graph=True)
    return torch.cat((grad[7:], -grad[:7]))


def _tvr_sigma(y_t, u2):
    """σ = (c2/c1) ∂H/∂u1 at α = 1 (H is linear in u1), from the torch H."""
    u1 = torch.tensor(0.5, dtype=torch.float64, requires_grad=True)
    (dh,) = torch.autograd.grad(_h_tvr(y_t, u1, u2, 1.0), u1, create_graph=True)
    return tvr.C2 / tvr.C1 * dh


def _saturated_points(count):
    """Points (model units) whose unconstrained thrust direction lies outside the gimbal cone, so that the
    gimbal sits at a limit and stays there along a short stretch of the flow (as on a singular arc)."""
    model = get_model('tvr')
    points = []
    rng = np.random.default_rng(21)
    while len(points) < count:
        y = _random_points(model, rng, 1)[0]
        y[5] = rng.uniform(-0.05, 0.05)  # a visible angular rate: the singular thrust is proportional to it
        if abs(tvr.gimbal_offset(y)) > 2.0 * tvr.GIMBAL_MAX:
            points.append(y)
    return points


def test_tvr_singular_law_is_the_derivative_chain_of_h():
    """σ, dσ/dt (for any thrust: it must not depend on u1) and σ̈ = 0 at the singular thrust, each against
    autograd of H along its own flow, with u2 held at its gimbal limit."""
    law = get_model('tvr').singular_arc
    for y in _saturated_points(20):
        u2 = min(max(tvr.gimbal_offset(y), -tvr.GIMBAL_MAX), tvr.GIMBAL_MAX)
        assert abs(u2) == tvr.GIMBAL_MAX
        u2_t = _tensor(u2)
        y_t = _tensor(y, grad=True)
        sigma = _tvr_sigma(y_t, u2_t)
        assert law.switching(y, 1.0) == pytest.approx(sigma.item(), rel=1e-10, abs=1e-12)
        (grad_sigma,) = torch.autograd.grad(sigma, y_t, create_graph=True)
        rates = [torch.dot(grad_sigma, _tvr_flow(y_t, _tensor(u1), u2_t)) for u1 in (0.0, 0.3, 1.0)]
        for rate in rates:
            assert law.switching_rate(y, 1.0) == pytest.approx(rates[0].item(), rel=1e-9, abs=1e-12)
            assert rate.item() == pytest.approx(rates[0].item(), rel=1e-9, abs=1e-12)
        (grad_rate,) = torch.autograd.grad(rates[0], y_t, create_graph=True)
        accelerations = [torch.dot(grad_rate, _tvr_flow(y_t, _tensor(u1), u2_t)).item() for u1 in (0.0, 1.0)]
        singular = -accelerations[0] / (accelerations[1] - accelerations[0])  # σ̈ is affine in u1
        u = np.empty(2)
        law.control(y, 1.0, u)
        assert u[0] == pytest.approx(singular, rel=1e-8, abs=1e-12)
        assert u[1] == u2
        # Kelley's slope ∂σ̈/∂u1 = (c1/m²)(Ṡ - 2 c2 P sin u2/R) (the law's docstring), Ṡ = (m/c2) σ̇
        psi = y[4] + u2
        along = y[9] * math.cos(psi) - y[10] * math.sin(psi)
        slope = tvr.C1 / y[6] ** 2 * (y[6] / tvr.C2 * rates[0].item() - 2.0 * tvr.C2 * along * math.sin(u2)
                                      / tvr.LEVER_ARM)
        assert accelerations[1] - accelerations[0] == pytest.approx(slope, rel=1e-8)
