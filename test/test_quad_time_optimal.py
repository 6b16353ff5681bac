"""QUAD-TOC as the time-optimal problem itself (α = 1): u1 and u2 bang-bang, u2 with a singular arc (λθ ≡ 0).

References: the singular-arc law against finite differences of the model's one Hamiltonian (λ̈θ = 0 at the
singular u2, Kelley's ∂λ̈θ/∂u2 = -(C1 C2 U1_MAX/m)|λv| < 0); on extremals from fixed states of A, the minimum
principle sampled along every arc (σ1 = λv·i_θ and σ2 = λθ with the signs of their bounds, λθ and λ̇θ below
1e-8 on the singular arc, u2 within [-1, 1] there, Kelley's condition), H ≡ 0 and the target under an
independent DOP853 re-integration, and an independent Hermite-Simpson transcription of α = 1 (IPOPT, 150
intervals, ``quality.direct_agreement``), whose t_f the extremal's must match within 1e-4 relative; the
regularised extremal (α = 1 - 1e-3, the multiple shooting) must land later.
"""
import math
from dataclasses import replace

import numpy as np
import pytest

from lander_guidance.optimal.quality import direct_agreement
from lander_guidance.optimal.singular import SINGULAR, ArcShooting, split_mode
from lander_guidance.optimal.solve import IndirectSolver
from lander_guidance.optimal.verify import reference_check
from lander_sim.models import quad
from lander_sim.problems import get_problem

PROBLEM = get_problem('quad-toc')
MODEL = PROBLEM.model
# the demo state and two more of A (x, z [m], vx, vz [m/s], θ [rad]) whose extremals have a singular u2 arc
STATES = (np.array([3.0, 12.0, 0.5, -0.5, 0.1]), np.array([1.0, 18.0, -0.6, -0.9, 0.2]),
          np.array([-2.0, 8.0, 0.0, 0.0, 0.0]))
SINGULAR_TOLERANCE = 1e-8  # |λθ|, |λ̇θ| on the singular arc (model units; the shooting converges to 1e-11)


def _flow(y, u, h=1e-5):
    """(ẋ, λ̇) = (∂H/∂λ, -∂H/∂x) by central differences of the model's Hamiltonian at the control u."""
    gradient = np.empty(10)
    for i in range(10):
        step = np.zeros(10)
        step[i] = h
        gradient[i] = (MODEL.hamiltonian(y + step, u, 1.0) - MODEL.hamiltonian(y - step, u, 1.0)) / (2 * h)
    return np.concatenate((gradient[5:], -gradient[:5]))


def _lambda_theta_acceleration(y, u, h=1e-4):
    """λ̈θ along the flow at u: the rate of λ̇θ = -∂H/∂θ (differences) along the flow (differences)."""
    flow = _flow(y, u)
    return (_flow(y + h * flow, u)[9] - _flow(y - h * flow, u)[9]) / (2 * h)


def _on_singular_surface(rng):
    """A random (x, λ) with λθ = 0 and i_θ = -λv/|λv| (so λ̇θ = 0 and σ1 = -|λv|)."""
    lower, upper = np.array(MODEL.initial_area_lower), np.array(MODEL.initial_area_upper)
    y = np.concatenate((rng.uniform(lower, upper), rng.normal(size=5)))
    y[4] = math.atan2(-y[7], -y[8])
    y[9] = 0.0
    return y


def test_singular_law_against_differences_of_H():
    rng = np.random.default_rng(3)
    u = np.empty(2)
    for _ in range(20):
        y = _on_singular_surface(rng)
        quad.singular_u2_control(y, 1.0, u)
        norm = math.hypot(y[7], y[8])
        assert u[0] == quad.U1_MAX
        assert quad.thrust_switching(y, 1.0) == pytest.approx(-norm, rel=1e-12)
        assert quad.pitch_switching_rate(y, 1.0) == pytest.approx(_flow(y, u)[9], abs=1e-8)
        assert abs(quad.pitch_switching_rate(y, 1.0)) < 1e-12
        # the closed form of the brief: u2 = (λvx λz - λvz λx) / (C2 |λv|²)
        assert u[1] == pytest.approx((y[7] * y[6] - y[8] * y[5]) / (quad.C2 * norm ** 2), rel=1e-10, abs=1e-12)
        kelley = -quad.C1 * quad.C2 * quad.U1_MAX / quad.MASS * norm  # ∂λ̈θ/∂u2, λ̈θ affine in u2
        assert abs(_lambda_theta_acceleration(y, u.copy())) < 1e-5 * abs(kelley)
        slope = 0.5 * (_lambda_theta_acceleration(y, np.array([u[0], 1.0]))
                       - _lambda_theta_acceleration(y, np.array([u[0], -1.0])))
        assert slope == pytest.approx(kelley, rel=1e-5)


def test_bang_bang_law_at_alpha_one():
    y = np.array([0.0, 5.0, 0.0, 0.0, 0.1, 0.1, 0.2, 0.3, -0.4, 0.05])
    u = np.empty(2)
    MODEL.optimal_control(y, 1.0, u)
    assert quad.thrust_switching(y, 1.0) < 0.0 and u[0] == quad.U1_MAX
    assert u[1] == -quad.U2_MAX  # λθ > 0
    y[9], y[7], y[8] = -0.05, -0.3, 0.4
    MODEL.optimal_control(y, 1.0, u)
    assert u[0] == quad.U1_MIN and u[1] == quad.U2_MAX


@pytest.fixture(scope='module')
def extremals():
    solver = IndirectSolver(problem=PROBLEM)
    solutions = [solver.solve(initial_state=x0) for x0 in STATES]
    return solver, solutions


def test_extremals_are_time_optimal_with_a_singular_arc(extremals):
    solver, solutions = extremals
    for solution in solutions:
        assert solver.criteria.rejects(solution) is None, solution.message
        assert solution.alpha == 1.0 and solution.arcs
        assert any(split_mode(arc.mode)[0] == SINGULAR for arc in solution.arcs)
        assert solution.cost == pytest.approx(solution.final_time, rel=1e-9)  # L = 1
        assert solution.max_abs_hamiltonian < 1e-9 and solution.final_state_error < 1e-9
        check = reference_check(problem=PROBLEM, solution=solution)
        assert check.final_state_error < 1e-6 and check.max_abs_hamiltonian < 1e-6


def test_minimum_principle_and_singular_arc_conditions(extremals):
    _, solutions = extremals
    for solution in solutions:
        shooting = ArcShooting.for_solution(problem=PROBLEM, solution=solution)
        y0, durations = shooting._start_and_durations(solution)
        assert shooting.first_violation(y0, durations) is None
        times, rows, _ = shooting.dense_trajectory(solution)
        for arc in solution.arcs:
            inside = (times > arc.start_s + 1e-6) & (times < arc.end_s - 1e-6)
            primary, secondary = split_mode(arc.mode)
            sigma1 = np.array([quad.thrust_switching(y, 1.0) for y in rows[inside]])
            assert np.all(sigma1 < 0.0) if secondary == 'upper' else np.all(sigma1 > 0.0)
            lam_theta = rows[inside, 9]
            if primary == SINGULAR:
                assert np.abs(lam_theta).max() < SINGULAR_TOLERANCE
                rates = [quad.pitch_switching_rate(y, 1.0) for y in rows[inside]]
                assert np.abs(rates).max() < SINGULAR_TOLERANCE
                u2 = np.array([shooting.control(y, arc.mode)[1] for y in rows[inside]])
                assert np.all(np.abs(u2) <= 1.0)
                slopes = [shooting.kelley_slope(y, secondary=secondary) for y in rows[inside][::20]]
                assert max(slopes) < 0.0
            else:
                assert np.all(lam_theta < 0.0) if primary == 'upper' else np.all(lam_theta > 0.0)


def test_final_time_agrees_with_direct_time_optimal_and_beats_the_regularised(extremals):
    solver, solutions = extremals
    agreement = direct_agreement(problem=PROBLEM, solutions=solutions)
    assert agreement.direct_failures == 0
    assert max(abs(g) for g in agreement.gaps) < 1e-4, agreement.gaps
    regularised = IndirectSolver(problem=replace(PROBLEM, alpha=PROBLEM.regularised_alpha, regularised_alpha=None))
    stand_in = regularised.solve(initial_state=STATES[0])
    assert regularised.criteria.rejects(stand_in) is None
    assert stand_in.final_time > solutions[0].final_time * (1.0 + 1e-3)
