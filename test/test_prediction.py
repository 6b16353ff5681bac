"""Delay compensation (lander_guidance.learning.prediction): the prediction is the true state the command will meet,
bad delays are clear errors, and a dispersed QUAD-TOC landing that misses without it lands with it."""
import numpy as np
import pytest

from lander_guidance.baselines.laws import make_policy
from lander_guidance.evaluation.closed_loop import fly
from lander_guidance.evaluation.metrics import evaluate_landing
from lander_guidance.evaluation.offline import draw_initial_states
from lander_guidance.learning.policy import default_model_dir, load_policy
from lander_guidance.learning.prediction import DelayCompensatedPolicy, delay_periods
from lander_sim.dispersions import DispersionSet, default_dispersions, landing_seed
from lander_sim.problems import get_problem
from policy_helpers import RecordingPolicy

QUAD_TOC = get_problem('quad-toc')
RATE_HZ = 100.0


@pytest.mark.parametrize('latency_s, delay_s', [(0.02, 0.01), (0.0, 0.03), (0.01, 0.0)])
def test_the_prediction_is_the_true_state_that_the_command_meets(latency_s, delay_s):
    """With only a latency L and a delay D (no other error: the true dynamics are the nominal ones, bit for bit), the
    state the network is asked at tick k >= L/T is the true state at t_k + D, states[k + D/T] of the flight, to
    1e-12. (Over the first L/T ticks the plant shows x_0, the vehicle held still before t = 0, and the prediction
    moves it: those differ.)"""
    dnn = RecordingPolicy(load_policy(default_model_dir('quad-toc')))
    dispersions = DispersionSet(name='latency and delay', state_latency_s=latency_s, control_delay_s=delay_s)
    policy = DelayCompensatedPolicy(policy=dnn, model=QUAD_TOC.model, delay_s=latency_s + delay_s,
                                    control_rate_hz=RATE_HZ)
    x0 = draw_initial_states(problem_name='quad-toc', n=1, seed=0)[0]
    run = fly(problem=QUAD_TOC, policy=policy, initial_state=x0, dispersions=dispersions,
              dispersion_seed=landing_seed(0))
    ahead, first = round(delay_s * RATE_HZ), round(latency_s * RATE_HZ)
    seen = np.array(dnn.seen)
    k = len(seen) - ahead
    assert k > 100
    np.testing.assert_allclose(seen[first:k], run.states[first + ahead:ahead + k], rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(run.observations[first:k] - seen[first:k])) > 1e-3  # not what the plant showed


@pytest.mark.parametrize('delay_s, message', [(0.015, 'only whole periods'), (-0.01, '>= 0'),
                                              (float('nan'), '>= 0')])
def test_bad_delays_are_clear_errors(delay_s, message):
    with pytest.raises(ValueError, match=message):
        delay_periods(delay_s=delay_s, control_rate_hz=RATE_HZ)
    assert delay_periods(delay_s=0.03, control_rate_hz=RATE_HZ) == 3


def test_no_delay_is_the_network_itself_and_a_baseline_is_compensated_alike():
    dnn = load_policy(default_model_dir('quad-toc'))
    assert make_policy(law='dnn', problem=QUAD_TOC, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ,
                       compensated_delay_s=0.0) is dnn
    baseline = make_policy(law='zem-zev', problem=QUAD_TOC, dnn=None, optimal=None, control_rate_hz=RATE_HZ,
                           compensated_delay_s=0.02)
    assert isinstance(baseline, DelayCompensatedPolicy) and baseline.periods == 2
    with pytest.raises(ValueError, match='only whole periods'):
        make_policy(law='mpc', problem=QUAD_TOC, dnn=None, optimal=None, control_rate_hz=RATE_HZ,
                    compensated_delay_s=0.015)
    with pytest.raises(ValueError, match='dnn law'):  # the DNN's own corrections stay its own
        make_policy(law='zem-zev', problem=QUAD_TOC, dnn=None, optimal=None, control_rate_hz=RATE_HZ,
                    terminal_radius_tu=3.0)


@pytest.mark.parametrize('problem_name', ['ssc-moc', 'quad-qc'])
def test_a_compensated_baseline_under_latency_and_delay_flies_its_undelayed_flight_late(problem_name):
    """ZEM/ZEV (stateless feedback) with only a latency L and a delay D, compensated: with the nominal model exact,
    the state it is asked at tick k >= L/T is the true x(t_k + D) (the test above), and the command acts from
    t_k + D, so from tick L/T on it flies the undelayed landing from x(L + D), L + D late: the commands agree to
    1e-9 over the whole landing (the reference: the same law flown without dispersions from x(L + D); over the first
    L/T ticks the plant shows x_0 and the prediction is off)."""
    problem = get_problem(problem_name)
    latency_s, delay_s = 0.01, 0.02
    dispersions = DispersionSet(name='latency and delay', state_latency_s=latency_s, control_delay_s=delay_s)
    policy = make_policy(law='zem-zev', problem=problem, dnn=None, optimal=None, control_rate_hz=RATE_HZ,
                         compensated_delay_s=latency_s + delay_s)
    x0 = draw_initial_states(problem_name=problem_name, n=1, seed=0)[0]
    delayed = fly(problem=problem, policy=policy, initial_state=x0, dispersions=dispersions,
                  dispersion_seed=landing_seed(0))
    ahead, first = round(delay_s * RATE_HZ), round(latency_s * RATE_HZ)
    reference = fly(problem=problem, policy=make_policy(law='zem-zev', problem=problem, dnn=None, optimal=None,
                                                        control_rate_hz=RATE_HZ),
                    initial_state=delayed.states[first + ahead])
    n = min(len(reference.controls), len(delayed.controls) - first) - 1
    assert n > 100
    scale = float(np.max(np.abs(problem.model.control_upper)))
    np.testing.assert_allclose(delayed.controls[first:first + n], reference.controls[:n], rtol=1e-9,
                               atol=1e-9 * scale)
    uncompensated = fly(problem=problem, policy=make_policy(law='zem-zev', problem=problem, dnn=None, optimal=None,
                                                            control_rate_hz=RATE_HZ),
                        initial_state=x0, dispersions=dispersions, dispersion_seed=landing_seed(0))
    m = min(n, len(uncompensated.controls) - first)
    assert np.max(np.abs(uncompensated.controls[first:first + m] - reference.controls[:m])) > 1e-6 * scale


# Landing 2 of `lander robustness --problem quad-toc --seed 0` under the default set (×1: 10 ms latency, 10 ms delay
# and the rest): the network alone ends on the time limit 20 tolerance units away (RESULTS.md, issue 14).
LANDING = 2


def test_a_dispersed_quad_toc_landing_misses_without_the_compensation_and_lands_with_it():
    dnn = load_policy(default_model_dir('quad-toc'))
    dispersions = default_dispersions(QUAD_TOC)
    x0 = draw_initial_states(problem_name='quad-toc', n=LANDING + 1, seed=0)[LANDING]
    outcomes = []
    for delay in (0.0, dispersions.state_latency_s + dispersions.control_delay_s):
        policy = make_policy(law='dnn', problem=QUAD_TOC, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ,
                             compensated_delay_s=delay)
        run = fly(problem=QUAD_TOC, policy=policy, initial_state=x0, dispersions=dispersions,
                  dispersion_seed=landing_seed(0, LANDING))
        outcomes.append(evaluate_landing(problem=QUAD_TOC, times=run.times, states=run.states,
                                         controls=run.applied_controls))
    bare, compensated = outcomes
    assert not bare.success and bare.distance_tolerance_units > 5.0
    assert compensated.success


def test_the_settings_that_keep_state_over_a_landing_are_the_ones_that_need_a_fresh_policy():
    """``keeps_landing_state`` (which settings make the guidance node build a fresh policy at each landing): a
    compensated delay keeps the commands in flight, a filter its estimate, MPC and convex a plan; the bare network,
    ZEM/ZEV and a (stateless) thrust margin keep nothing."""
    from lander_guidance.baselines.laws import keeps_landing_state

    assert keeps_landing_state(law='dnn', compensated_delay_s=0.02)
    assert keeps_landing_state(law='dnn', navigation_filter=default_dispersions(QUAD_TOC))
    assert keeps_landing_state(law='mpc') and keeps_landing_state(law='convex')
    assert not keeps_landing_state(law='dnn') and not keeps_landing_state(law='zem-zev')
    policy = make_policy(law='dnn', problem=QUAD_TOC, dnn=load_policy(default_model_dir('quad-toc')), optimal=None,
                         control_rate_hz=RATE_HZ, compensated_delay_s=0.02)
    assert isinstance(policy, DelayCompensatedPolicy)  # the setting that keeps state gives a stateful wrapper
