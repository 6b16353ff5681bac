"""The QUAD's thrust estimate (lander_guidance.learning.thrust_estimate): it converges to the thrust acceleration
factor the plant flies (the reference: the draw of ``landing_errors``), its σ is honest under the navigation noise,
the correction is the documented one, with no dispersions the flight is the network's bit for bit, and bad settings
are clear errors."""
import math

import numpy as np
import pytest

from lander_guidance.baselines.laws import keeps_landing_state, make_policy
from lander_guidance.evaluation.closed_loop import fly
from lander_guidance.evaluation.offline import draw_initial_states
from lander_guidance.learning.policy import default_model_dir, load_policy
from lander_guidance.learning.thrust_estimate import (ThrustAdaptedPolicy, ThrustEstimator, check_estimator_set)
from lander_sim.dispersions import DispersedPlant, DispersionSet, default_dispersions, landing_errors, landing_seed
from lander_sim.models import quad
from lander_sim.problems import get_problem

RATE_HZ = 100.0
QUAD_TOC = get_problem('quad-toc')
QUAD_QC = get_problem('quad-qc')
DEFAULT = default_dispersions(QUAD_TOC)
THRUST_MASS = DispersionSet(name='thrust and mass', thrust_scale_sigma=0.02, mass_sigma=0.02)
X0 = np.array([0.0, 10.0, 0.5, -1.0, 0.1])


def _commands(ticks: int) -> np.ndarray:
    """A synthetic flight's commands: 1 s at the minimum thrust, then full thrust, a slow pitch rate throughout."""
    u1 = np.where(np.arange(ticks) < 100, quad.U1_MIN, quad.U1_MAX)
    return np.column_stack((u1, np.full(ticks, -0.05)))


def _fly_synthetic(*, dispersions: DispersionSet, index: int, ticks: int = 150) -> tuple[ThrustEstimator, float]:
    """The estimator designed for ``dispersions`` and fed by a DispersedPlant flying them over ``_commands`` (the
    guidance's view: the states shown, the commands given), and the plant's true factor k = thrust scale / mass
    ratio."""
    seed = landing_seed(7, index)
    plant = DispersedPlant(problem=QUAD_TOC, dispersions=dispersions, seed=seed, initial_state=X0,
                           control_rate_hz=RATE_HZ, physics_dt_s=0.001)
    estimator = ThrustEstimator(model=QUAD_TOC.model, dispersions=dispersions, control_rate_hz=RATE_HZ,
                                delay_s=dispersions.state_latency_s + dispersions.control_delay_s)
    for command in _commands(ticks):
        estimator.observe(plant.observation())
        estimator.command(command)
        plant.advance(command)
    errors = landing_errors(dispersions=dispersions, model=QUAD_TOC.model, seed=seed)
    return estimator, errors.thrust_scale / errors.mass_ratio


@pytest.mark.parametrize('index', range(4))
def test_without_noise_the_estimate_is_the_plants_thrust_factor(index):
    """Thrust and mass errors alone (no noise, no delay): the shown velocities move exactly as k × the nominal thrust
    impulse, so after 1.5 s k̂ is the drawn k within 1e-9 (measured: 5e-14; the prior, 1/σ_k² = 1250 against the 1e12 (s/m)² weight
    of a noiseless velocity, is all that separates them)."""
    estimator, k = _fly_synthetic(dispersions=THRUST_MASS, index=index)
    assert abs(k - 1.0) > 1e-3  # a draw with an error to find
    assert estimator.scale == pytest.approx(k, abs=1e-9)


def test_under_the_default_set_the_estimate_is_within_its_sigma():
    """The whole default set (2 cm/s noise, 1 + 1 periods of latency and delay, known; steering errors): over 16
    landings, the error of k̂ after 1.5 s (1 s at the minimum thrust, 0.5 s at full) in units of its own σ has an
    RMS below 2 (an honest σ gives 1; measured 1.27), and σ(k̂) is below 0.2 % (measured 0.056 %)."""
    normalised = []
    for index in range(16):
        estimator, k = _fly_synthetic(dispersions=DEFAULT, index=index)
        assert estimator.sigma < 0.002
        normalised.append((estimator.scale - k) / estimator.sigma)
    assert math.sqrt(np.mean(np.square(normalised))) < 2.0


def test_before_any_information_the_estimate_is_the_prior():
    estimator = ThrustEstimator(model=QUAD_TOC.model, dispersions=DEFAULT, control_rate_hz=RATE_HZ, delay_s=0.02)
    assert estimator.scale == 1.0
    assert estimator.sigma == pytest.approx(math.hypot(0.02, 0.02))


class _Echo:
    """A policy that returns a fixed control and keeps the state it was asked at."""

    def __init__(self, u1: float) -> None:
        self.u1, self.seen = u1, None

    def __call__(self, state):
        self.seen = np.array(state)
        return np.array([self.u1, 0.3])


class _Known:
    """An estimator double: a fixed k̂."""

    def __init__(self, scale: float) -> None:
        self.scale = scale


@pytest.mark.parametrize('scale, bang_bang, u1, expected_u1, virtual', [
    (0.96, True, 0.5, 0.5 / 0.96, True),  # weak, time-optimal: divided, the braking matched
    (0.96, True, 1.0, 1.0, True),  # at full thrust the division is clipped
    (0.96, False, 0.5, 0.5 / 0.96, False),  # quadratic cost: divided only
    (1.04, True, 1.0, 1.0 / 1.04, False),  # strong: divided only
    (1.04, False, 0.5, 0.5 / 1.04, False),  # strong, quadratic cost: divided
    (1.04, False, quad.U1_MIN, quad.U1_MIN, False),  # below the lower bound: clipped
    (1.0, True, 0.7, 0.7, False),  # no error estimated: the policy itself
])
def test_the_correction_is_the_documented_one(scale, bang_bang, u1, expected_u1, virtual):
    inner = _Echo(u1)
    policy = ThrustAdaptedPolicy(policy=inner, model=QUAD_TOC.model, estimator=_Known(scale), bang_bang=bang_bang)
    u = policy(X0)
    assert u[0] == pytest.approx(expected_u1, rel=1e-15)
    assert u[1] == 0.3
    expected = X0.copy()
    if virtual:
        a = quad.C1 / quad.MASS
        expected[2] = X0[2] / math.sqrt(scale)
        expected[3] = X0[3] / math.sqrt((scale * a - quad.GRAVITY) / (a - quad.GRAVITY))
    np.testing.assert_allclose(inner.seen, expected, rtol=1e-15)


@pytest.mark.parametrize('problem', [QUAD_TOC, QUAD_QC], ids=lambda p: p.name)
@pytest.mark.parametrize('through_plant', [False, True])
def test_with_no_dispersions_the_flight_is_the_networks_bit_for_bit(problem, through_plant):
    """Two states of ``lander robustness --seed 0``: with the estimate on (designed for the default set) and no
    dispersions — the undispersed loop, or the plant at the set's ×0 as ``lander robustness`` flies it — every
    residual is rounding (below ``ROUNDING_SCALE``), k̂ stays 1 and the flight is the bare network's, bit for bit."""
    dnn = load_policy(default_model_dir(problem.name))
    zero = DEFAULT.scaled(0.0) if through_plant else None
    for index, x0 in enumerate(draw_initial_states(problem_name=problem.name, n=2, seed=0)):
        options = {'dispersions': zero, 'dispersion_seed': landing_seed(0, index)} if through_plant else {}
        bare = fly(problem=problem, policy=dnn, initial_state=x0, **options)
        policy = make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ,
                             thrust_estimate=DEFAULT)
        estimated = fly(problem=problem, policy=policy, initial_state=x0, **options)
        assert policy.estimator.scale == 1.0
        np.testing.assert_array_equal(estimated.states, bare.states)
        np.testing.assert_array_equal(estimated.controls, bare.controls)


def test_a_weak_engine_no_longer_stops_far_below_the_landing_point():
    """Landing 5 of ``lander robustness --seed 0`` under thrust and mass errors alone (its drawn k = 0.964, the
    weak-engine case of docs/robustness.md): the bare network's descent stops 0.66 m below the landing point; with
    the estimate (exact here: no noise) the final burn starts on the weak engine's stopping curve and the lowest
    true altitude is within 0.2 m of it (measured: 0.659 m and 0.061 m below)."""
    dnn = load_policy(default_model_dir('quad-toc'))
    x0 = draw_initial_states(problem_name='quad-toc', n=6, seed=0)[5]
    lowest = {}
    for name, estimate in (('bare', None), ('estimated', THRUST_MASS)):
        policy = make_policy(law='dnn', problem=QUAD_TOC, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ,
                             thrust_estimate=estimate)
        run = fly(problem=QUAD_TOC, policy=policy, initial_state=x0, dispersions=THRUST_MASS,
                  dispersion_seed=landing_seed(0, 5))
        lowest[name] = float(run.states[:, 1].min())
    assert lowest['bare'] < -0.6
    assert lowest['estimated'] > -0.2


def test_bad_settings_are_clear_errors():
    with pytest.raises(ValueError, match="the QUAD's; ssc has a mass state"):  # a lander's is its own
        ThrustEstimator(model=get_problem('ssc-moc').model, dispersions=default_dispersions(get_problem('ssc-moc')),
                        control_rate_hz=RATE_HZ)
    with pytest.raises(ValueError, match='thrust_scale_sigma or mass_sigma > 0'):
        check_estimator_set(model=QUAD_TOC.model, dispersions=DispersionSet(navigation_sigma={'vz': 0.02}))
    with pytest.raises(ValueError, match='only whole periods'):
        ThrustEstimator(model=QUAD_TOC.model, dispersions=DEFAULT, control_rate_hz=RATE_HZ, delay_s=0.015)
    with pytest.raises(ValueError, match='settings of the dnn law'):
        make_policy(law='zem-zev', problem=QUAD_TOC, dnn=None, optimal=None, control_rate_hz=RATE_HZ,
                    thrust_estimate=DEFAULT)
    policy = make_policy(law='dnn', problem=QUAD_TOC, dnn=_Echo(0.5), optimal=None, control_rate_hz=RATE_HZ,
                         thrust_estimate=DEFAULT)
    with pytest.raises(ValueError, match='one state'):
        policy(np.zeros((2, 5)))
    assert keeps_landing_state(law='dnn', thrust_estimate=DEFAULT)
