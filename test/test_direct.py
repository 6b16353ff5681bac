"""Direct transcription of QUAD-QC: dynamics twin, convergence, costate estimates, Hamiltonian, mesh refinement."""
from __future__ import annotations

import numpy as np
import pytest

from lander_guidance.optimal.direct import (DirectSolution, casadi_dynamics, casadi_running_cost,
                                            solve_direct)
from lander_sim.problems import get_problem

PROBLEM = get_problem('quad-qc')
MODEL = PROBLEM.model


def _random_states(count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lower, upper = np.array(MODEL.initial_area_lower), np.array(MODEL.initial_area_upper)
    return lower + (upper - lower) * rng.random((count, MODEL.n_state))


STATES = _random_states(3, seed=2018)


def _u_star(state: np.ndarray, costate: np.ndarray) -> np.ndarray:
    out = np.empty(MODEL.n_control)
    MODEL.optimal_control(np.concatenate([state, costate]), PROBLEM.alpha, out)
    return out


def _hamiltonians(sol: DirectSolution) -> np.ndarray:
    return np.array([MODEL.hamiltonian(np.concatenate([x, lam]), u, PROBLEM.alpha)
                     for x, lam, u in zip(sol.states, sol.costates, sol.controls)])


@pytest.fixture(scope='module')
def solutions() -> list[DirectSolution]:
    return [solve_direct(problem=PROBLEM, initial_state=x0, intervals=60) for x0 in STATES]


def test_casadi_dynamics_match_model():
    f = casadi_dynamics(MODEL)
    running = casadi_running_cost(MODEL)
    rng = np.random.default_rng(0)
    lower, upper = np.array(MODEL.initial_area_lower), np.array(MODEL.initial_area_upper)
    for _ in range(50):
        x = lower + (upper - lower) * rng.random(MODEL.n_state)
        x[4] = rng.uniform(-np.pi, np.pi)
        u = rng.uniform(MODEL.control_lower, MODEL.control_upper)
        expected = MODEL.state_derivative(x, u)
        np.testing.assert_allclose(np.asarray(f(x, u)).ravel(), expected, rtol=0, atol=1e-12)
        assert abs(float(running(u, 0.3)) - MODEL.running_cost(u, 0.3)) < 1e-12


def test_solves_reach_target(solutions):
    for sol in solutions:
        assert sol.success, sol.message
        assert sol.states.shape == (61, 5) and sol.controls.shape == (61, 2) and sol.costates.shape == (61, 5)
        assert np.max(np.abs(sol.states[-1] - np.array(MODEL.target))) < 1e-6
        assert np.all(sol.controls >= np.array(MODEL.control_lower) - 1e-8)
        assert np.all(sol.controls <= np.array(MODEL.control_upper) + 1e-8)
        assert 0.5 < sol.final_time < 10.0
        # cost is the quadrature of L on the returned controls (Simpson with midpoints)
        h = sol.final_time / sol.intervals
        nodes = PROBLEM.running_cost(sol.controls)
        mids = PROBLEM.running_cost(sol.midpoint_controls)
        assert sol.cost == pytest.approx(h / 6 * (nodes[:-1] + 4 * mids + nodes[1:]).sum(), rel=1e-10)


def test_costates_reproduce_controls(solutions):
    # The node estimates satisfy the discrete control stationarity, so the match is at solver tolerance
    # (observed < 1e-9 mean); 1e-6 leaves room. Midpoint costates -μ_k do the same at the midpoints.
    for sol in solutions:
        u_star = np.array([_u_star(x, lam) for x, lam in zip(sol.states, sol.costates)])
        assert np.mean(np.abs(u_star[1:-1] - sol.controls[1:-1])) < 1e-6
        u_mid = np.array([_u_star(x, lam) for x, lam in zip(sol.midpoint_states, sol.midpoint_costates)])
        assert np.mean(np.abs(u_mid - sol.midpoint_controls)) < 1e-6
        # The end nodes use the boundary multipliers: close, not exact. The gap is discretisation error of
        # the end control (λθ moves fast near t_f): observed ≤ 0.074 at K = 60, ≤ 0.021 at K = 120 on 20 states.
        for k in (0, -1):
            assert np.max(np.abs(_u_star(sol.states[k], sol.costates[k]) - sol.controls[k])) < 0.1


def test_hamiltonian_vanishes(solutions):
    # Free final time: H ≡ 0. At K = 60 on 20 random states: median |H| ≤ 5.4e-5 L, max |H| ≤ 4.2e-3 L (L ≈ 130),
    # the max sitting at the corners where u2 leaves or meets its bound (it falls like h^2.5 under refinement).
    for sol in solutions:
        H = _hamiltonians(sol)
        scale = float(np.mean(PROBLEM.running_cost(sol.controls)))
        assert np.median(np.abs(H)) < 3e-4 * scale
        assert np.max(np.abs(H)) < 1e-2 * scale


def test_costates_follow_adjoint_equations(solutions):
    # λ̇ = -∂H/∂x: λr constant, λv linear with slope -λr, λθ as in augmented_rhs (finite differences on nodes).
    for sol in solutions:
        lam = sol.costates
        spread = np.max(np.abs(lam[:, :2] - lam[:, :2].mean(axis=0)))
        assert spread < 1e-3 * (1.0 + np.max(np.abs(lam[:, :2])))
        rate = np.gradient(lam, sol.times, axis=0, edge_order=2)
        expected = np.empty_like(lam)
        for k, (x, l) in enumerate(zip(sol.states, lam)):
            out = np.empty(10)
            MODEL.augmented_rhs(np.concatenate([x, l]), PROBLEM.alpha, out)
            expected[k] = out[5:]
        scale = 1.0 + np.max(np.abs(expected), axis=0)
        assert np.all(np.max(np.abs(rate - expected)[2:-2], axis=0) / scale < 0.05)


def test_initial_costate_is_cost_gradient():
    # λ(0) = ∂J*/∂x0: central differences of the optimal cost (warm-started repeated solves).
    x0 = STATES[0]
    base = solve_direct(problem=PROBLEM, initial_state=x0)
    step = 1e-4
    gradient = np.empty(MODEL.n_state)
    for i in range(MODEL.n_state):
        dx = np.zeros(MODEL.n_state)
        dx[i] = step
        plus = solve_direct(problem=PROBLEM, initial_state=x0 + dx, warm_start=base)
        minus = solve_direct(problem=PROBLEM, initial_state=x0 - dx, warm_start=base)
        assert plus.success and minus.success
        gradient[i] = (plus.cost - minus.cost) / (2 * step)
    np.testing.assert_allclose(base.costates[0], gradient, rtol=1e-4, atol=1e-4)


def test_mesh_refinement(solutions):
    for x0, coarse in zip(STATES, solutions):
        fine = solve_direct(problem=PROBLEM, initial_state=x0, intervals=120)
        assert fine.success
        assert abs(coarse.cost - fine.cost) < 0.005 * fine.cost
        assert abs(coarse.final_time - fine.final_time) < 0.005 * fine.final_time


def test_trapezoidal_agrees():
    x0 = STATES[1]
    trap = solve_direct(problem=PROBLEM, initial_state=x0, intervals=60, method='trapezoidal')
    hs = solve_direct(problem=PROBLEM, initial_state=x0, intervals=60)
    assert trap.success and trap.midpoint_states is None
    assert abs(trap.cost - hs.cost) < 0.005 * hs.cost
    u_star = np.array([_u_star(x, lam) for x, lam in zip(trap.states, trap.costates)])
    assert np.mean(np.abs(u_star[1:-1] - trap.controls[1:-1])) < 1e-6
    # trapezoidal costates are first order near the ends: H observed ≈ 1e-3 L inside, 1e-2 L at the ends
    scale = float(np.mean(PROBLEM.running_cost(trap.controls)))
    assert np.max(np.abs(_hamiltonians(trap))) < 2e-2 * scale


def test_a_trajectory_guess_starts_ipopt_at_its_optimum(solutions):
    """From samples of its own optimum (60 intervals, re-solved on 90 so that the guess must be
    interpolated), IPOPT reaches the cold run's cost (Hermite-Simpson, 90 intervals) in fewer iterations."""
    x0, source = STATES[0], solutions[0]
    cold = solve_direct(problem=PROBLEM, initial_state=x0, intervals=90)
    guided = solve_direct(problem=PROBLEM, initial_state=x0, intervals=90,
                          trajectory_guess=(source.times, source.states, source.controls, source.final_time))
    assert cold.success and guided.success
    assert guided.cost == pytest.approx(cold.cost, rel=1e-6)
    assert guided.iterations < cold.iterations


def test_bad_method():
    with pytest.raises(ValueError):
        solve_direct(problem=PROBLEM, initial_state=STATES[0], method='euler')
