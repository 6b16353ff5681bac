"""ZEM/ZEV guidance (lander_guidance.baselines.zem_zev): its time to go is the energy optimum, and it lands."""
import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from lander_guidance.baselines.zem_zev import ZemZevPolicy, time_to_go, zem_zev_acceleration
from lander_guidance.evaluation.closed_loop import fly
from lander_sim.problems import get_problem


def _energy(*, r, v, gravity, t_go):
    """∫|a|² dt of the fixed-time energy-optimal landing: a is linear in time from a(0) = 6 ZEM/t² - 2 ZEV/t to
    a(t) = -6 ZEM/t² + 4 ZEV/t (Guo, Hawkins & Wie 2013), so the integral is t (|a0|² + a0·a1 + |a1|²) / 3."""
    a0 = zem_zev_acceleration(r=r, v=v, gravity=gravity, t_go=t_go)
    g = np.array([0.0, -gravity])
    zem, zev = -(r + v * t_go + 0.5 * g * t_go ** 2), -(v + g * t_go)
    a1 = -6.0 * zem / t_go ** 2 + 4.0 * zev / t_go
    return t_go * (a0 @ a0 + a0 @ a1 + a1 @ a1) / 3.0


@pytest.mark.parametrize('r, v, gravity', [((150.0, 1500.0), (5.0, -20.0), 1.6229),
                                           ((-3.0, 12.0), (0.5, -0.5), 9.81)])
def test_the_time_to_go_minimises_the_energy_of_the_landing(r, v, gravity):
    r, v = np.array(r), np.array(v)
    t_go = time_to_go(r=r, v=v, gravity=gravity)
    best = minimize_scalar(lambda t: _energy(r=r, v=v, gravity=gravity, t_go=t), bounds=(0.1, 1000.0),
                           method='bounded', options={'xatol': 1e-8})
    assert t_go == pytest.approx(best.x, rel=1e-5)


def test_the_zem_zev_acceleration_reaches_the_target_of_a_free_point_mass():
    """Flown open-loop (a linear in time, from the law at t = 0), the point mass ends at rest at the target."""
    r0, v0, gravity = np.array([150.0, 1500.0]), np.array([5.0, -20.0]), 1.6229
    t_go = time_to_go(r=r0, v=v0, gravity=gravity)
    a0 = zem_zev_acceleration(r=r0, v=v0, gravity=gravity, t_go=t_go)
    g = np.array([0.0, -gravity])
    zem, zev = -(r0 + v0 * t_go + 0.5 * g * t_go ** 2), -(v0 + g * t_go)
    a1 = -6.0 * zem / t_go ** 2 + 4.0 * zev / t_go
    # r(t) = r0 + v0 t + g t²/2 + a0 t²/2 + (a1 - a0) t²/6, v(t) = v0 + g t + a0 t + (a1 - a0) t/2
    r_f = r0 + v0 * t_go + 0.5 * (g + a0) * t_go ** 2 + (a1 - a0) * t_go ** 2 / 6.0
    v_f = v0 + (g + a0) * t_go + 0.5 * (a1 - a0) * t_go
    np.testing.assert_allclose(r_f, 0.0, atol=1e-9 * 1500.0)
    np.testing.assert_allclose(v_f, 0.0, atol=1e-9 * 20.0)


@pytest.mark.parametrize('name', ['ssc-moc', 'quad-qc'])
def test_zem_zev_lands_the_nominal_case(name):
    problem = get_problem(name)
    run = fly(problem=problem, policy=ZemZevPolicy(problem=problem), initial_state=problem.default_initial_state)
    assert run.end_reason == 'target'
    assert any(problem.in_success_region(x) for x in run.states)
