"""The navigation filter (lander_guidance.learning.filtering): it brings the noisy navigation state closer to the
truth, off it is the network itself, a TVR-QC landing that misses on its noisy navigation lands through it, and bad
settings are clear errors."""
import numpy as np
import pytest

from lander_guidance.baselines.laws import make_policy
from lander_guidance.evaluation.closed_loop import fly
from lander_guidance.evaluation.metrics import evaluate_landing
from lander_guidance.evaluation.offline import draw_initial_states
from lander_guidance.learning.filtering import NavigationFilterPolicy
from lander_guidance.learning.policy import default_model_dir, load_policy
from lander_sim.dispersions import DispersionSet, default_dispersions, landing_seed
from lander_sim.problems import get_problem
from policy_helpers import RecordingPolicy

RATE_HZ = 100.0
TVR_QC = get_problem('tvr-qc')
QUAD_QC = get_problem('quad-qc')


def _noise_only(problem):
    return DispersionSet(name='noise', navigation_sigma=dict(default_dispersions(problem).navigation_sigma))


@pytest.mark.parametrize('problem_name, factor', [('tvr-qc', 3.0), ('quad-qc', 1.1)])
def test_the_filter_is_closer_to_the_truth_than_the_navigation(problem_name, factor):
    """Landing 0 of `lander robustness --seed 0` flown through the filter under the default set's navigation noise
    alone: for every state with noise, the RMS error of the filtered state against the true one is at least
    ``factor`` times below the raw noise's. TVR (σ 2 m, 0.05 m/s, 1e-4 rad, 1e-5 rad/s at 100 Hz over a 49 s
    landing, slow dynamics): measured 6.2-30 times below (ω and v_z the least), 3 asserted; QUAD-QC (a 4 s landing
    whose thrust error of 2.8 % in the process noise, about 0.04 m/s a period, exceeds the 0.02 m/s velocity
    noise, so the filter stays close to the measured v_z): measured 1.34 (v_z) to 12 times below, 1.1 asserted."""
    problem = get_problem(problem_name)
    dnn = RecordingPolicy(load_policy(default_model_dir(problem_name)))
    policy = NavigationFilterPolicy(policy=dnn, model=problem.model, dispersions=default_dispersions(problem),
                                    control_rate_hz=RATE_HZ)
    x0 = draw_initial_states(problem_name=problem_name, n=1, seed=0)[0]
    run = fly(problem=problem, policy=policy, initial_state=x0, dispersions=_noise_only(problem),
              dispersion_seed=landing_seed(0, 0))
    seen = np.array(dnn.seen)
    truth = run.states[:len(seen)]  # no latency: tick k shows the true state of tick k, plus noise
    raw_rms = np.sqrt(np.mean((run.observations - truth) ** 2, axis=0))
    filtered_rms = np.sqrt(np.mean((seen - truth) ** 2, axis=0))
    noisy = [i for i, name in enumerate(problem.model.state_names) if name in _noise_only(problem).navigation_sigma]
    assert len(seen) > 100
    for i in noisy:
        assert filtered_rms[i] * factor < raw_rms[i], (problem.model.state_names[i], filtered_rms[i], raw_rms[i])


def test_filter_off_is_the_network_itself_and_flies_todays_flight():
    """No filter (the default): make_policy gives the network object itself, so a dispersed flight is today's, array
    for array; with the filter, the network is asked at other states."""
    dnn = load_policy(default_model_dir('quad-qc'))
    assert make_policy(law='dnn', problem=QUAD_QC, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ) is dnn
    assert make_policy(law='dnn', problem=QUAD_QC, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ,
                       navigation_filter=None) is dnn
    x0 = draw_initial_states(problem_name='quad-qc', n=1, seed=0)[0]
    dispersions = default_dispersions(QUAD_QC)
    runs = [fly(problem=QUAD_QC, policy=policy, initial_state=x0, dispersions=dispersions,
                dispersion_seed=landing_seed(0, 0))
            for policy in (dnn, make_policy(law='dnn', problem=QUAD_QC, dnn=dnn, optimal=None,
                                            control_rate_hz=RATE_HZ, navigation_filter=None))]
    for field in ('times', 'states', 'controls', 'applied_controls', 'observations'):
        np.testing.assert_array_equal(getattr(runs[0], field), getattr(runs[1], field))
    filtered = fly(problem=QUAD_QC, policy=make_policy(law='dnn', problem=QUAD_QC, dnn=dnn, optimal=None,
                                                       control_rate_hz=RATE_HZ, navigation_filter=dispersions),
                   initial_state=x0, dispersions=dispersions, dispersion_seed=landing_seed(0, 0))
    assert not np.array_equal(filtered.controls[:50], runs[0].controls[:50])


# Landing 0 of `lander robustness --problem tvr-qc --seed 0` under the default set's navigation noise alone: the
# network alone ends on the time limit 1.30 tolerance units away, its attitude 0.026° from upright at its closest
# (the tolerance is 0.02°); through the filter it lands (bench/noise_diagnosis.py, docs/robustness.md).
LANDING = 0


def test_a_noisy_tvr_qc_landing_misses_without_the_filter_and_lands_with_it():
    dnn = load_policy(default_model_dir('tvr-qc'))
    x0 = draw_initial_states(problem_name='tvr-qc', n=LANDING + 1, seed=0)[LANDING]
    outcomes = []
    for design in (None, default_dispersions(TVR_QC)):
        policy = make_policy(law='dnn', problem=TVR_QC, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ,
                             navigation_filter=design)
        run = fly(problem=TVR_QC, policy=policy, initial_state=x0, dispersions=_noise_only(TVR_QC),
                  dispersion_seed=landing_seed(0, LANDING))
        outcomes.append(evaluate_landing(problem=TVR_QC, times=run.times, states=run.states,
                                         controls=run.applied_controls).success)
    assert outcomes == [False, True]


@pytest.mark.parametrize('settings, message', [
    ({'dispersions': DispersionSet(name='none')}, 'navigation_sigma > 0'),
    ({'dispersions': DispersionSet(navigation_sigma={'omega': 1e-5})}, 'not a state of quad'),
    ({'correlation_time_s': 0.0}, 'correlation time'),
    ({'correlation_time_s': float('nan')}, 'correlation time'),
    ({'delay_s': 0.015}, 'only whole periods'),
    ({'control_rate_hz': -1.0}, 'control rate'),
])
def test_bad_settings_are_clear_errors(settings, message):
    arguments = {'policy': lambda x: np.zeros(2), 'model': QUAD_QC.model,
                 'dispersions': default_dispersions(QUAD_QC), 'control_rate_hz': RATE_HZ, **settings}
    with pytest.raises(ValueError, match=message):
        NavigationFilterPolicy(**arguments)


def test_a_baseline_refuses_a_filter():
    with pytest.raises(ValueError, match='dnn law'):
        make_policy(law='zem-zev', problem=QUAD_QC, dnn=None, optimal=None, control_rate_hz=RATE_HZ,
                    navigation_filter=default_dispersions(QUAD_QC))
