"""The thrust margin latched on the final burn (lander_guidance.learning.final_burn): its phases by hand, a strong
engine that the stateless margin stops outside the success region and this one inside it, a fresh landing after
``reset``, its settings through ``make_policy``, and TVR-MOC's weak engine that stops below the target without it."""
import math

import numpy as np
import pytest

from lander_guidance.baselines.laws import keeps_landing_state, make_policy
from lander_guidance.learning.final_burn import FinalBurnMarginPolicy, check_margin_rule, idle_rule_note
from lander_guidance.learning.margin import ThrustMarginPolicy
from lander_guidance.learning.policy import default_model_dir, load_policy
from lander_sim.integrator import Propagator
from lander_sim.models.moon import C1_N, GRAVITY_M_S2
from lander_sim.problems import get_problem

SSC_MOC = get_problem('ssc-moc')
MARGIN = 0.03
BAND_M = 5.0  # half the landers' 10 m position tolerance, as make_policy sets it


class _Scripted:
    """A stand-in network: the control set in ``u`` (changed by the test between calls)."""

    def __init__(self, u):
        self.u = np.asarray(u, dtype=float)

    def __call__(self, state):
        return self.u.copy()


def _u_stop(m, h, vz, axis=0.0):
    """The stopping throttle by hand: m (g + v_z^2 / (2 h)) / (c1 cos phi)."""
    return m * (GRAVITY_M_S2 + vz * vz / (2.0 * h)) / (C1_N * math.cos(axis))


def _vz_at(u_stop, m, h, axis=0.0):
    """The descent speed (negative) at height h [m] at which the stopping throttle is u_stop."""
    return -math.sqrt(2.0 * h * (u_stop * C1_N * math.cos(axis) / m - GRAVITY_M_S2))


def test_the_three_phases_by_hand():
    """Before the final burn the network's control is returned as it is; a coast ahead of the weaker engine's curve
    arms the rule; on the curve u1 = u_stop; ahead of it, never more than u_stop (the network's coast stays a coast);
    once an engine 3 % strong at full thrust would stop within the band, full thrust, held."""
    network = _Scripted([1.0, 0.2])
    policy = FinalBurnMarginPolicy(policy=network, model=SSC_MOC.model, margin=MARGIN, stop_band_m=BAND_M)
    m, h = 9000.0, 400.0
    past = np.array([3.0, h, 1.0, _vz_at(1.05, m, h, 0.2), m])  # a start burn past the curve: not armed
    assert np.array_equal(policy(past), [1.0, 0.2]) and not policy.armed
    ahead = np.array([3.0, h, 1.0, _vz_at(0.90, m, h, 0.2), m])
    assert np.array_equal(policy(ahead), [1.0, 0.2]) and not policy.armed  # the network burns: no arming
    network.u = np.array([0.0, 0.2])
    assert np.array_equal(policy(ahead), [0.0, 0.2]) and policy.armed and not policy.on_final_burn
    on = np.array([3.0, h, 1.0, _vz_at(0.985, m, h), m])  # coasting, the curve is the vertical one (u2 taken as 0)
    network.u = np.array([0.0, 0.0])
    u = policy(on)
    assert policy.on_final_burn and u[1] == 0.0
    assert u[0] == pytest.approx(_u_stop(m, h, on[3]), rel=1e-12) and u[0] == pytest.approx(0.985, rel=1e-12)
    network.u = np.array([0.0, 0.2])
    assert policy(ahead)[0] == 0.0  # ahead, the network coasting: a coast
    network.u = np.array([1.0, 0.2])
    assert policy(ahead)[0] == pytest.approx(_u_stop(m, h, ahead[3], 0.2), rel=1e-12)  # ahead, firing: u_stop
    assert policy(ahead)[0] == pytest.approx(0.90, rel=1e-12)
    # the stop of an engine 3 % strong at full thrust pointed down: h - v^2 / (2 ((1 + d) c1 / m - g))
    low = 40.0
    near = np.array([0.5, low, 0.1, _vz_at(0.97, m, low), m])
    strong = (1.0 + MARGIN) * C1_N / m - GRAVITY_M_S2
    assert policy.strong_engine_stop_m(near) == pytest.approx(low - near[3] ** 2 / (2.0 * strong), rel=1e-12)
    assert policy.strong_engine_stop_m(near) < BAND_M
    network.u = np.array([0.0, 0.0])
    assert policy(near)[0] == 1.0 and policy.at_full_thrust
    assert policy(ahead)[0] == 1.0  # held, whatever the state shows
    climbing = np.array([0.5, 3.0, 0.0, 0.4, m])  # not descending: the network's
    assert np.array_equal(policy(climbing), [0.0, 0.0])


def test_a_coasting_networks_steering_does_not_move_the_curve():
    """While the network coasts its u2 points no thrust: ahead of the weaker engine's vertical curve no u2 starts the
    final burn (the network's coast is returned, bit for bit), though on a u2 near 90° the axis's own u_stop is past
    1 − δ; on the vertical curve every u2 starts it. (SSC-MOC seed 0's landing 14 at ×2: latched at its apex by a
    coast at u2 = 1.29, it fired sideways, its thrust estimate read the steering error as a 26 % strong engine and
    the vehicle crashed.)"""
    m, h = 9700.0, 1900.0
    ahead = np.array([40.0, h, -1.0, _vz_at(0.90, m, h), m])
    on = np.array([40.0, h, -1.0, _vz_at(0.985, m, h), m])
    sideways_past = 0
    for u2 in np.linspace(-math.pi, math.pi, 73):
        network = _Scripted([0.0, u2])
        policy = FinalBurnMarginPolicy(policy=network, model=SSC_MOC.model, margin=MARGIN, stop_band_m=BAND_M)
        stopping = ThrustMarginPolicy(policy=network, model=SSC_MOC.model, margin=MARGIN)
        sideways = stopping.stopping_throttle_one(ahead, network.u)
        for _ in range(3):
            assert np.array_equal(policy(ahead), [0.0, u2]) and policy.armed and not policy.on_final_burn
        sideways_past += sideways >= 1.0 - MARGIN  # the axis's own curve test would have started the burn here
        policy(on)
        assert policy.on_final_burn
    assert sideways_past >= 4  # u2 within ~20° of ±90°: the case the test is about


# A vertical descent from 800 m at 40 m/s, 10 t, flown by the shipped SSC-MOC network. The guidance is shown the mass
# times `ratio`: the true thrust acceleration c1 u / m is then `ratio` times the one it believes, c1 u / (ratio m)
# (an engine that much stronger, or weaker below 1, than the nominal one).
DESCENT = (0.0, 800.0, 0.0, -40.0, 10000.0)


def _descend(policy, ratio):
    """(height [m] where the descent first stops, whether the true state entered the success region)."""
    step = Propagator(model=SSC_MOC.model, duration=0.01, physics_dt=0.001)  # 100 Hz, the simulator's 1 ms steps
    x, stop, landed = np.array(DESCENT), None, False
    for _ in range(12000):
        shown = x.copy()
        shown[4] *= ratio
        after = step(x, np.asarray(policy(shown), dtype=float))
        if stop is None and x[3] < 0.0 <= after[3]:
            stop = float(after[1])
        landed = landed or SSC_MOC.in_success_region(after)
        x = after
        if (stop is not None and x[1] > stop + 20.0) or x[1] < -100.0:
            break
    return stop, landed


def test_an_engine_3_percent_strong_stops_within_the_band_where_the_stateless_margin_stops_outside_the_tolerance():
    """The mechanism of docs/robustness.md: the stateless margin hands a strong engine back to the network's full
    thrust ahead of the curve, and it stops 14.6 m up (outside the 10 m tolerance); the final-burn rule stops it at
    the band it was designed for (5 m: the engine 3 % strong at full thrust from the curve of the engine 3 % weak),
    and the nominal and the weak engine between the band and the landing point's tolerance."""
    dnn = load_policy(default_model_dir('ssc-moc'))
    stateless_stop, stateless_landed = _descend(ThrustMarginPolicy(policy=dnn, model=SSC_MOC.model, margin=MARGIN),
                                                1.03)
    assert stateless_stop > 10.0 and not stateless_landed
    policy = FinalBurnMarginPolicy(policy=dnn, model=SSC_MOC.model, margin=MARGIN, stop_band_m=BAND_M)
    stops = {}
    for ratio in (1.03, 1.0, 0.97):
        policy.reset()
        stops[ratio], landed = _descend(policy, ratio)
        assert landed, ratio
    assert stops[1.03] == pytest.approx(BAND_M, abs=0.2)  # 100 Hz steps and the falling mass: 5.06 m measured
    assert 0.0 < stops[1.0] < stops[1.03]
    assert -SSC_MOC.tolerances.position_m < stops[0.97] < 0.0  # the weak engine, on its own curve: 4.7 m below


def test_reset_gives_the_same_landing_twice_and_a_fresh_policy_the_same():
    dnn = load_policy(default_model_dir('ssc-moc'))
    policy = FinalBurnMarginPolicy(policy=dnn, model=SSC_MOC.model, margin=MARGIN, stop_band_m=BAND_M)
    first = _descend(policy, 1.0)
    assert policy.at_full_thrust
    policy.reset()
    assert not (policy.armed or policy.on_final_burn or policy.at_full_thrust)
    assert _descend(policy, 1.0) == first
    assert _descend(FinalBurnMarginPolicy(policy=dnn, model=SSC_MOC.model, margin=MARGIN,
                                          stop_band_m=BAND_M), 1.0) == first


def test_make_policy_flies_the_rule_with_half_the_position_tolerance_and_a_fresh_one_per_landing():
    dnn = load_policy(default_model_dir('ssc-moc'))
    policy = make_policy(law='dnn', problem=SSC_MOC, dnn=dnn, optimal=None, control_rate_hz=100.0,
                         thrust_margin=MARGIN, thrust_margin_rule='final-burn')
    assert isinstance(policy, FinalBurnMarginPolicy)
    assert policy.stop_band_m == SSC_MOC.tolerances.position_m / 2.0 and policy.margin == MARGIN
    assert isinstance(make_policy(law='dnn', problem=SSC_MOC, dnn=dnn, optimal=None, control_rate_hz=100.0,
                                  thrust_margin=MARGIN), ThrustMarginPolicy)  # the stateless rule stays the default
    assert make_policy(law='dnn', problem=SSC_MOC, dnn=dnn, optimal=None, control_rate_hz=100.0,
                       thrust_margin_rule='final-burn') is dnn  # no margin: the network itself
    # the guidance node builds a fresh policy at each /lander/episode for the settings that keep state
    assert keeps_landing_state(law='dnn', thrust_margin=MARGIN, thrust_margin_rule='final-burn')
    assert not keeps_landing_state(law='dnn', thrust_margin=MARGIN)
    assert not keeps_landing_state(law='dnn', thrust_margin=0.0, thrust_margin_rule='final-burn')


@pytest.mark.parametrize('settings, message', [
    ({'margin': 0.0}, 'needs a thrust margin'), ({'margin': 0.6}, 'fraction'),
    ({'stop_band_m': 0.0}, 'stop band'), ({'stop_band_m': math.inf}, 'stop band'),
    ({'model': get_problem('quad-qc').model}, 'no mass state')])
def test_bad_settings_are_clear_errors(settings, message):
    arguments = {'policy': _Scripted([0.0, 0.0]), 'model': SSC_MOC.model, 'margin': MARGIN, 'stop_band_m': BAND_M}
    with pytest.raises(ValueError, match=message):
        FinalBurnMarginPolicy(**{**arguments, **settings})


def test_a_rule_on_no_margin_is_named_as_idle():
    """The guidance node logs this note and the CLI refuses the pair: the rule alone would fly the bare network."""
    assert idle_rule_note(thrust_margin=0.0, rule='final-burn') == (
        "thrust margin rule 'final-burn' with a thrust margin of 0 flies the network bare")
    assert idle_rule_note(thrust_margin=MARGIN, rule='final-burn') is None
    assert idle_rule_note(thrust_margin=0.0, rule='stateless') is None  # the default rule on no margin: nothing asked


def test_an_unknown_rule_and_a_batch_of_states_are_clear_errors():
    with pytest.raises(ValueError, match="unknown thrust margin rule 'latched'; known: stateless, final-burn"):
        check_margin_rule('latched')
    with pytest.raises(ValueError, match='unknown thrust margin rule'):
        make_policy(law='dnn', problem=SSC_MOC, dnn=_Scripted([0.0, 0.0]), optimal=None, control_rate_hz=100.0,
                    thrust_margin=MARGIN, thrust_margin_rule='latched')
    policy = FinalBurnMarginPolicy(policy=_Scripted([0.0, 0.0]), model=SSC_MOC.model, margin=MARGIN,
                                   stop_band_m=BAND_M)
    with pytest.raises(ValueError, match='one state'):
        policy(np.zeros((2, 5)))


TVR_MOC = get_problem('tvr-moc')


def _tvr_descend(policy, x0, ratio):
    """``_descend`` for TVR-MOC from ``x0``, the guidance shown the mass times ``ratio`` (the true thrust acceleration
    ``ratio`` times the one it believes): (height [m] where the descent first stops, whether the true state entered
    the success region, the propellant used up to the entry or the end [kg])."""
    step = Propagator(model=TVR_MOC.model, duration=0.01, physics_dt=0.001)
    x, stop, landed = np.array(x0, dtype=float), None, False
    for _ in range(12000):
        shown = x.copy()
        shown[6] *= ratio
        after = step(x, TVR_MOC.model.clip_control(np.asarray(policy(shown), dtype=float)))
        if stop is None and x[3] < 0.0 <= after[3]:
            stop = float(after[1])
        landed = TVR_MOC.in_success_region(after)
        x = after
        if landed or (stop is not None and x[1] > stop + 40.0) or x[1] < -200.0:
            break
    return stop, landed, float(x0[6] - x[6])


def test_tvr_moc_a_weak_engine_stops_below_the_target_where_the_final_burn_margin_lands_it():
    """TVR-MOC's dispersed misses from its walks' start states (docs/robustness.md): the network's full-thrust final
    burn on an engine weaker than believed stops below the target, outside the 10 m position tolerance, and the
    network then climbs away at full thrust, the terminal regulator's share handed back as the climb takes the
    vehicle out of its radius. The final-burn margin flies the burn on the curve of an engine 3 % weak, and the same
    landing enters the success region; the nominal engine lands either way, for about the same propellant.
    The state: landing 12 of ``bench/walk_start_dispersed.py --problem tvr-moc --seed 0`` (a vertical descent), which
    the default set's thrust error alone (−1.65 %) makes miss; here the engine is 1.5 % weak."""
    lower, upper = TVR_MOC.walk_start_area
    x0 = np.random.default_rng(0).uniform(lower, upper, size=(20, TVR_MOC.model.n_state))[12]
    dnn = load_policy(default_model_dir('tvr-moc'))

    def law(**margin):
        return make_policy(law='dnn', problem=TVR_MOC, dnn=dnn, optimal=None, control_rate_hz=100.0,
                           terminal_radius_tu=3.0, **margin)

    final_burn = {'thrust_margin': MARGIN, 'thrust_margin_rule': 'final-burn'}
    stop, landed, _ = _tvr_descend(law(), x0, 0.985)
    assert stop < -TVR_MOC.tolerances.position_m and not landed
    stop, landed, _ = _tvr_descend(law(**final_burn), x0, 0.985)
    assert landed
    _, plain_landed, plain_propellant = _tvr_descend(law(), x0, 1.0)
    _, margin_landed, margin_propellant = _tvr_descend(law(**final_burn), x0, 1.0)
    assert plain_landed and margin_landed
    assert margin_propellant == pytest.approx(plain_propellant, rel=0.01)
