"""The landers' thrust estimate (lander_guidance.learning.lander_thrust_estimate): it converges to the thrust
acceleration factor the plant flies (the reference: k = thrust scale × mass ratio of ``landing_errors``' draw), its
σ is honest under the navigation noise, the correction shows the documented mass, with no dispersions the flight is
the policy's own bit for bit, and bad settings are clear errors."""
import math

import numpy as np
import pytest

from lander_guidance.baselines.laws import make_policy
from lander_guidance.evaluation.closed_loop import fly
from lander_guidance.evaluation.offline import draw_initial_states
from lander_guidance.learning.flight_options import flight_options
from lander_guidance.learning.lander_thrust_estimate import LanderThrustEstimator, VirtualMassPolicy
from lander_guidance.learning.policy import default_model_dir, load_policy
from lander_guidance.learning.thrust_estimate import ThrustEstimator, check_estimator_set
from lander_sim.dispersions import DispersedPlant, DispersionSet, default_dispersions, landing_errors, landing_seed
from lander_sim.problems import get_problem

RATE_HZ = 100.0
LANDERS = ('ssc-moc', 'rwsc-moc', 'tvr-moc')
THRUST_MASS = DispersionSet(name='thrust, mass, Isp, gravity', thrust_scale_sigma=0.01, mass_sigma=0.01,
                            isp_sigma=0.01, gravity_sigma=0.001)
FINAL_BURN = {'thrust_margin': 0.03, 'thrust_margin_rule': 'final-burn'}


def _fly_synthetic(*, problem, dispersions: DispersionSet, index: int, coast: int = 100,
                   burn: int = 300) -> tuple[LanderThrustEstimator, float]:
    """The estimator designed for ``dispersions`` fed by a DispersedPlant flying them from the problem's first
    ``lander evaluate --seed 0`` state (the guidance's view: the states shown, the commands given): ``coast``
    periods with the engine off, then ``burn`` at full thrust, the steering control 0; and the plant's k."""
    x0 = draw_initial_states(problem_name=problem.name, n=1, seed=0)[0]
    seed = landing_seed(7, index)
    plant = DispersedPlant(problem=problem, dispersions=dispersions, seed=seed, initial_state=x0,
                           control_rate_hz=RATE_HZ, physics_dt_s=0.001)
    estimator = LanderThrustEstimator(model=problem.model, dispersions=dispersions, control_rate_hz=RATE_HZ,
                                      delay_s=dispersions.state_latency_s + dispersions.control_delay_s)
    for tick in range(coast + burn):
        command = np.zeros(problem.model.n_control)
        command[0] = 0.0 if tick < coast else 1.0
        estimator.observe(plant.observation())
        estimator.command(command)
        plant.advance(command)
    errors = landing_errors(dispersions=dispersions, model=problem.model, seed=seed)
    return estimator, errors.thrust_scale * errors.mass_ratio


@pytest.mark.parametrize('name', LANDERS)
@pytest.mark.parametrize('index', range(3))
def test_without_noise_the_estimate_is_the_plants_thrust_factor(name, index):
    """Thrust, mass, Isp and gravity errors without noise or delay: after 1 s coasting and 3 s at full thrust k̂ is
    the drawn k within 1e-6 (measured: 8e-8 at most over the nine; what is left is the products of two errors the
    linear model drops), and ê_g the drawn gravity error within 1e-8 (measured: 2.4e-10)."""
    problem = get_problem(name)
    estimator, k = _fly_synthetic(problem=problem, dispersions=THRUST_MASS, index=index)
    assert abs(k - 1.0) > 1e-3  # a draw with an error to find
    assert estimator.scale == pytest.approx(k, abs=1e-6)
    errors = landing_errors(dispersions=THRUST_MASS, model=problem.model, seed=landing_seed(7, index))
    assert estimator.gravity_deviation == pytest.approx(errors.gravity_ratio - 1.0, abs=1e-8)


@pytest.mark.parametrize('name', ('ssc-moc', 'rwsc-moc'))
def test_under_the_default_set_the_estimate_is_within_its_sigma(name):
    """The whole default set (5 cm/s and 2 m noise, 2 + 2 periods of latency and delay, known; steering errors):
    over 12 landings, after 1 s coasting and 3 s at full thrust, the error of k̂ in units of its own σ has an RMS
    below 2 (an honest σ gives 1; measured 1.07 on SSC-MOC, 1.05 on RWSC-MOC) and σ(k̂) is below 0.15 % (measured
    0.082 % and 0.085 % at most)."""
    problem = get_problem(name)
    normalised = []
    for index in range(12):
        estimator, k = _fly_synthetic(problem=problem, dispersions=default_dispersions(problem), index=index)
        assert estimator.sigma < 0.0015
        normalised.append((estimator.scale - k) / estimator.sigma)
    assert math.sqrt(np.mean(np.square(normalised))) < 2.0


def test_before_any_firing_the_estimate_is_the_prior_and_the_gauge_then_gives_k_to_the_isp_sigma():
    """Coasting, nothing tells k: k̂ = 1, σ = √(σ_T² + σ_m²). At the first firing the noiseless gauge gives
    ρ = k/(1 + ε_Isp) − 1 exactly: σ(k̂) = (1/σ_k² + 1/σ_Isp²)^(−1/2) = 0.816 % for the default set's 1 %, 1 %, 1 %
    (to 1e-4: the first firing's velocities add a little; measured 0.81648 %)."""
    problem = get_problem('ssc-moc')
    dispersions = default_dispersions(problem)
    estimator, _ = _fly_synthetic(problem=problem, dispersions=dispersions, index=0, coast=50, burn=0)
    assert estimator.scale == 1.0
    assert estimator.sigma == pytest.approx(math.hypot(0.01, 0.01), rel=1e-12)
    estimator, _ = _fly_synthetic(problem=problem, dispersions=dispersions, index=0, coast=50, burn=6)
    assert estimator.sigma == pytest.approx((1 / 0.01 ** 2 / 2 + 1 / 0.01 ** 2) ** -0.5, abs=1e-4)


class _Echo:
    """A policy that keeps the state it was asked at."""

    def __init__(self) -> None:
        self.seen = None

    def __call__(self, state):
        self.seen = state
        return np.array([0.7, 0.1])


class _Known:
    """An estimator double: a fixed k̂ and ê_g."""

    def __init__(self, scale: float, gravity_deviation: float) -> None:
        self.scale, self.gravity_deviation = scale, gravity_deviation


@pytest.mark.parametrize('scale, gravity_deviation', [(0.97, 0.0), (1.02, 0.0), (0.98, 0.002), (1.0, -0.001)])
def test_the_correction_shows_the_mass_whose_nominal_engine_brakes_as_the_estimated_one(scale, gravity_deviation):
    """The mass shown is m / k_b, k_b = k̂ − ê_g g m / c1; the control is the policy's own; at full thrust straight
    up the nominal deceleration of the state shown is the estimated vehicle's, k̂ c1/m − (1 + ê_g) g (to 1e-12)."""
    problem = get_problem('rwsc-moc')
    model = problem.model
    x = draw_initial_states(problem_name=problem.name, n=1, seed=0)[0]
    inner = _Echo()
    policy = VirtualMassPolicy(policy=inner, model=model, estimator=_Known(scale, gravity_deviation))
    np.testing.assert_array_equal(policy(x), [0.7, 0.1])
    c1, g, m = model.parameters['c1_N'], model.parameters['gravity_m_s2'], x[5]
    k_b = scale - gravity_deviation * g * m / c1
    expected = x.copy()
    expected[5] = m / k_b
    np.testing.assert_allclose(inner.seen, expected, rtol=1e-15)
    assert c1 / inner.seen[5] - g == pytest.approx(scale * c1 / m - (1 + gravity_deviation) * g, abs=1e-12)


def test_with_nothing_estimated_the_state_is_passed_on_as_given():
    inner = _Echo()
    x = draw_initial_states(problem_name='ssc-moc', n=1, seed=0)[0]
    VirtualMassPolicy(policy=inner, model=get_problem('ssc-moc').model, estimator=_Known(1.0, 0.0))(x)
    assert inner.seen is x


def _flight_options(problem) -> dict:
    """``make_policy``'s settings of the problem's flight options, less the thrust estimate."""
    options = flight_options(problem.name)
    return {'thrust_margin': options.thrust_margin, 'thrust_margin_rule': options.margin_rule,
            'terminal_radius_tu': options.terminal_radius_tu, 'terminal_reach_s': options.terminal_reach_s,
            'navigation_filter': default_dispersions(problem) if options.filter_navigation else None}


@pytest.mark.parametrize('name', ('ssc-moc', 'rwsc-moc', 'tvr-moc', 'ssc-qc'))
@pytest.mark.parametrize('through_plant', [False, True])
def test_with_no_dispersions_the_flight_is_the_policys_bit_for_bit(name, through_plant):
    """Two states of ``lander robustness --seed 0``: with the estimate on (designed for the default set) and no
    dispersions — the undispersed loop, or the plant at the set's ×0 as ``lander robustness`` flies it — every
    residual is zero or rounding, k̂ stays 1, ê_g 0, and the flight is that of the problem's other flight options
    without the estimate (the final-burn margin, the regulator and its reach; TVR-MOC's filter too), bit for bit."""
    problem = get_problem(name)
    dnn = load_policy(default_model_dir(name))
    zero = default_dispersions(problem).scaled(0.0) if through_plant else None
    options = _flight_options(problem)
    for index, x0 in enumerate(draw_initial_states(problem_name=name, n=2, seed=0)):
        dispersed = {'dispersions': zero, 'dispersion_seed': landing_seed(0, index)} if through_plant else {}
        plain = make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ, **options)
        bare = fly(problem=problem, policy=plain, initial_state=x0, **dispersed)
        policy = make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ,
                             thrust_estimate=default_dispersions(problem), thrust_estimate_delay_s=0.0, **options)
        estimated = fly(problem=problem, policy=policy, initial_state=x0, **dispersed)
        assert policy.estimator.scale == 1.0 and policy.estimator.gravity_deviation == 0.0
        np.testing.assert_array_equal(estimated.states, bare.states)
        np.testing.assert_array_equal(estimated.controls, bare.controls)


def test_the_filter_is_shown_the_mass_as_the_gauge_reports_it():
    """With a navigation filter the chain is estimate → filter → correction → margin → regulator → network: the
    filter's model explains the gauge's mass, not a virtual one that steps as k̂ moves."""
    problem = get_problem('tvr-moc')
    policy = make_policy(law='dnn', problem=problem, dnn=_Echo(), optimal=None, control_rate_hz=RATE_HZ,
                         thrust_estimate=default_dispersions(problem), thrust_estimate_delay_s=0.04,
                         **_flight_options(problem))
    chain = []
    while policy is not None:
        chain.append(type(policy).__name__)
        policy = getattr(policy, 'policy', None)
    assert chain == ['ThrustEstimatingPolicy', 'NavigationFilterPolicy', 'VirtualMassPolicy', 'FinalBurnMarginPolicy',
                     'TerminalHandoverPolicy', '_Echo']


def test_a_strong_engine_traced_miss_lands_with_the_estimate():
    """RWSC-MOC, ``lander robustness --seed 1 --flight-options`` landing 8 at ×1 (docs/robustness.md: k = 1.030,
    thrust 0.6 % strong and the mass reported 2.4 % heavy, with the navigation noise): with the final-burn margin
    alone it stops 10-12 m above the target and climbs away (a miss); with the estimate it lands, and k̂ at the end
    is the drawn k within 3 σ(k̂) (measured: lands at 0.41 tu)."""
    problem = get_problem('rwsc-moc')
    dnn = load_policy(default_model_dir(problem.name))
    dispersions = default_dispersions(problem)
    x0 = draw_initial_states(problem_name=problem.name, n=9, seed=1)[8]
    seed = landing_seed(1, 8)
    errors = landing_errors(dispersions=dispersions, model=problem.model, seed=seed)
    k = errors.thrust_scale * errors.mass_ratio
    assert k == pytest.approx(1.030, abs=5e-4)
    landed = {}
    for name, estimate in (('margin', {}), ('estimated', {'thrust_estimate': dispersions,
                                                          'thrust_estimate_delay_s': 0.04})):
        policy = make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ,
                             **FINAL_BURN, **estimate)
        run = fly(problem=problem, policy=policy, initial_state=x0, dispersions=dispersions, dispersion_seed=seed)
        landed[name] = run.end_reason == 'target'
        if estimate:
            assert abs(policy.estimator.scale - k) < 3.0 * policy.estimator.sigma
    assert landed == {'margin': False, 'estimated': True}


def test_bad_settings_are_clear_errors():
    ssc = get_problem('ssc-moc')
    quad = get_problem('quad-toc').model
    assert check_estimator_set(model=ssc.model, dispersions=default_dispersions(ssc)) is not None
    with pytest.raises(ValueError, match='thrust_scale_sigma or mass_sigma > 0'):
        LanderThrustEstimator(model=ssc.model, dispersions=DispersionSet(isp_sigma=0.01), control_rate_hz=RATE_HZ)
    with pytest.raises(ValueError, match='only whole periods'):
        LanderThrustEstimator(model=ssc.model, dispersions=THRUST_MASS, control_rate_hz=RATE_HZ, delay_s=0.015)
    with pytest.raises(ValueError, match='needs a mass state'):
        LanderThrustEstimator(model=quad, dispersions=THRUST_MASS.__class__(thrust_scale_sigma=0.01),
                              control_rate_hz=RATE_HZ)
    with pytest.raises(ValueError, match="the QUAD's; ssc has a mass state"):
        ThrustEstimator(model=ssc.model, dispersions=THRUST_MASS, control_rate_hz=RATE_HZ)
    with pytest.raises(ValueError, match='only whole periods'):
        make_policy(law='dnn', problem=ssc, dnn=_Echo(), optimal=None, control_rate_hz=RATE_HZ,
                    thrust_estimate=THRUST_MASS, thrust_estimate_delay_s=0.025)
    policy = make_policy(law='dnn', problem=ssc, dnn=_Echo(), optimal=None, control_rate_hz=RATE_HZ,
                         thrust_estimate=THRUST_MASS)
    with pytest.raises(ValueError, match='one state'):
        policy(np.zeros((2, 5)))
