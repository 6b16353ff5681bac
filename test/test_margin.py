"""The thrust margin of a lander policy (lander_guidance.learning.margin): the stopping rule, its errors, and a
dispersed SSC-MOC landing that it turns from a miss into a landing at nearly the nominal propellant."""
import math

import numpy as np
import pytest

from lander_guidance.baselines.laws import make_policy
from lander_guidance.evaluation.closed_loop import fly
from lander_guidance.evaluation.metrics import evaluate_landing
from lander_guidance.evaluation.offline import draw_initial_states
from lander_guidance.learning.margin import ThrustMarginPolicy, check_thrust_margin
from lander_guidance.learning.policy import default_model_dir, load_policy
from lander_sim.dispersions import DispersedPlant, DispersionSet, landing_seed
from lander_sim.models.moon import C1_N, GRAVITY_M_S2
from lander_sim.problems import get_problem

SSC_MOC = get_problem('ssc-moc')


class _Fixed:
    """A stand-in network: always ``u``; keeps the states it was shown."""

    def __init__(self, u):
        self.u, self.seen = np.asarray(u, dtype=float), []

    def __call__(self, state):
        self.seen.append(np.array(state))
        return np.broadcast_to(self.u, np.shape(state)[:-1] + self.u.shape).copy()


def test_the_stopping_throttle_replaces_u1_on_the_stopping_curve_of_the_weaker_engine_and_nowhere_else():
    """u_stop = m (g + v_z^2 / (2 h)) / (c1 cos phi), by hand for SSC (phi = u2): on the curve (u_stop >= 1 - delta)
    u1 is min(1, u_stop), off it the network's; u2 is always the network's; the caller's state is left alone."""
    network = _Fixed([0.0, 0.2])
    policy = ThrustMarginPolicy(policy=network, model=SSC_MOC.model, margin=0.03)
    c1, g = C1_N, GRAVITY_M_S2
    m, h = 9000.0, 200.0
    vz_curve = -math.sqrt(2.0 * h * (0.985 * c1 * math.cos(0.2) / m - g))  # u_stop = 0.985, within the margin
    on = np.array([3.0, h, 1.0, vz_curve, m])
    kept = on.copy()
    u = policy(on)
    assert np.array_equal(on, kept) and np.array_equal(network.seen[0], kept)
    assert u[0] == pytest.approx(m * (g + vz_curve ** 2 / (2.0 * h)) / (c1 * math.cos(0.2)), rel=1e-12)
    assert u[0] == pytest.approx(0.985, rel=1e-12) and u[1] == 0.2
    early = np.array([3.0, h, 1.0, 0.9 * vz_curve, m])  # u_stop well below 0.97: the network's coast
    climbing = np.array([3.0, h, 1.0, 5.0, m])
    late = np.array([3.0, h, 1.0, 1.2 * vz_curve, m])  # u_stop > 1: full thrust
    assert np.array_equal(policy(early), [0.0, 0.2]) and np.array_equal(policy(climbing), [0.0, 0.2])
    assert np.array_equal(policy(late), [1.0, 0.2])
    batch = policy(np.vstack([on, early, late]))
    np.testing.assert_allclose(batch, [u, [0.0, 0.2], [1.0, 0.2]], rtol=1e-15)
    # RWSC: the thrust axis is the attitude state, not the control
    rwsc = get_problem('rwsc-moc').model
    tilted = ThrustMarginPolicy(policy=_Fixed([0.0, 0.0]), model=rwsc, margin=0.03)
    x = np.array([3.0, h, 1.0, vz_curve, 0.2, m])
    assert tilted(x)[0] == pytest.approx(0.985, rel=1e-12)


@pytest.mark.parametrize('problem', ['ssc-moc', 'rwsc-moc', 'tvr-moc'])
def test_the_one_state_stopping_throttle_is_the_batch_one_bit_for_bit(problem):
    """``stopping_throttle_one`` (floats, the one-state path of both margin rules) against ``stopping_throttle``
    (arrays) on 2,000 states spread over descents and climbs, heights down to below the floor and tilted axes: equal
    bit for bit, NaN in the same places (the rule does not apply)."""
    model = get_problem(problem).model
    rng = np.random.default_rng(7)
    n = 2000
    states = rng.uniform(-100.0, 100.0, (n, model.n_state))
    states[:, model.altitude_index] = rng.uniform(-1.0, 1500.0, n)
    states[:, model.velocity_indices[-1]] = rng.uniform(-80.0, 10.0, n)
    states[:, model.state_names.index('m')] = rng.uniform(6000.0, 12000.0, n)
    for k, name in enumerate(model.state_names):
        if name in ('theta', 'phi', 'omega'):
            states[:, k] = rng.uniform(-1.8, 1.8, n)
    controls = np.column_stack([rng.uniform(0.0, 1.0, n)] + [rng.uniform(-1.8, 1.8, n)] * (model.n_control - 1))
    policy = ThrustMarginPolicy(policy=_Fixed(np.zeros(model.n_control)), model=model, margin=0.03)
    batch = policy.stopping_throttle(states, controls)
    one = np.array([policy.stopping_throttle_one(x, u) for x, u in zip(states, controls)])
    assert np.array_equal(one, batch, equal_nan=True)
    assert 0.2 * n < np.count_nonzero(np.isnan(one)) < 0.8 * n  # both kinds of state are in the sample


def test_no_margin_is_the_network_itself():
    dnn = load_policy(default_model_dir('ssc-moc'))
    assert make_policy(law='dnn', problem=SSC_MOC, dnn=dnn, optimal=None, control_rate_hz=100.0) is dnn
    assert make_policy(law='dnn', problem=SSC_MOC, dnn=dnn, optimal=None, control_rate_hz=100.0,
                       thrust_margin=0.0) is dnn


@pytest.mark.parametrize('margin, problem, message', [
    (-0.01, 'ssc-moc', 'fraction'), (0.5, 'ssc-moc', 'fraction'), (float('nan'), 'ssc-moc', 'fraction'),
    (True, 'ssc-moc', 'fraction'), (0.03, 'quad-qc', 'no mass state')])
def test_bad_margins_are_clear_errors(margin, problem, message):
    with pytest.raises(ValueError, match=message):
        check_thrust_margin(model=get_problem(problem).model, margin=margin)
    check_thrust_margin(model=get_problem(problem).model, margin=0.0)  # off is fine everywhere


def test_a_margin_is_refused_for_a_baseline_law():
    with pytest.raises(ValueError, match='dnn law'):
        make_policy(law='zem-zev', problem=SSC_MOC, dnn=None, optimal=None, control_rate_hz=100.0,
                    thrust_margin=0.03)


# Landing 16 of `lander robustness --problem ssc-moc --seed 0`: under the default set's thrust error alone (1σ 1 %)
# its draw is a thrust 1.77 % low; the network alone stops about 12 m below the landing point and never enters the
# success region (bench/dispersion_parts.py --parts thrust, docs/robustness.md).
THRUST_ONLY = DispersionSet(name='thrust', thrust_scale_sigma=0.01)
LANDING = 16


def _fly(policy, dispersions):
    x0 = draw_initial_states(problem_name='ssc-moc', n=LANDING + 1, seed=0)[LANDING]
    run = fly(problem=SSC_MOC, policy=policy, initial_state=x0, dispersions=dispersions,
              dispersion_seed=landing_seed(0, LANDING))
    return run, evaluate_landing(problem=SSC_MOC, times=run.times, states=run.states, controls=run.applied_controls)


def test_a_thrust_1_8_percent_low_misses_without_the_margin_and_lands_with_it_at_nearly_the_same_propellant():
    dnn = load_policy(default_model_dir('ssc-moc'))
    plant = DispersedPlant(problem=SSC_MOC, dispersions=THRUST_ONLY, seed=landing_seed(0, LANDING),
                           initial_state=SSC_MOC.default_initial_state, control_rate_hz=100.0, physics_dt_s=0.001)
    assert plant.errors.thrust_scale == pytest.approx(1.0 - 0.0177, abs=5e-5)
    run, bare = _fly(dnn, THRUST_ONLY)
    assert not bare.success and run.end_reason == 'time limit'
    assert bare.distance_r > 11.0  # closest approach, m: beyond the 10 m tolerance
    margin = ThrustMarginPolicy(policy=dnn, model=SSC_MOC.model, margin=0.03)
    _, kept = _fly(margin, THRUST_ONLY)
    assert kept.success
    _, nominal = _fly(dnn, DispersionSet(name='none'))
    _, nominal_margin = _fly(margin, DispersionSet(name='none'))
    assert nominal.success and nominal_margin.success
    # the margin's nominal price: under 1 % more propellant than the network alone, undispersed
    assert nominal_margin.cost == pytest.approx(nominal.cost, rel=0.01)
