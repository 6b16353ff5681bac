"""The terminal regulator (``lander_guidance.learning.terminal``): hover holds the target on every model, the
closed loop is stable, the regulator alone brings a state a few tolerance units off into the success region on the
nonlinear model, and the handover leaves the network alone outside its radius; the reach (the regulator taking the first
receding state it lands within a horizon) predicts the regulator's own flight, keeps what it takes, is off bit for bit,
and lands a TVR-QC landing that rises past the target and climbs away."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from lander_guidance.baselines.laws import keeps_landing_state, make_policy
from lander_guidance.evaluation.closed_loop import LoopSettings, fly
from lander_guidance.evaluation.offline import draw_initial_states
from lander_guidance.learning.policy import default_model_dir, load_policy
from lander_guidance.learning.terminal import (TerminalHandoverPolicy, TerminalRegulator, shared_regulator,
                                               state_tolerances)
from lander_sim.problems import PROBLEMS, get_problem

RATE_HZ = 100.0


def _upper_mass(problem, regulator):
    return np.asarray([problem.model.initial_area_upper[i] for i in regulator.parameter_indices], dtype=float)


@pytest.mark.parametrize('name', sorted(PROBLEMS))
def test_hover_holds_the_target_and_the_discrete_closed_loop_is_stable(name):
    problem = get_problem(name)
    regulator = TerminalRegulator(problem=problem, control_rate_hz=RATE_HZ)
    for fraction in (0.0, 1.0):  # the lightest and the heaviest vehicle of A
        lower, upper = (np.asarray(problem.model.initial_area_lower), np.asarray(problem.model.initial_area_upper))
        parameters = (lower + fraction * (upper - lower))[regulator.parameter_indices]
        u_hover, k, room = regulator.gain(parameters=parameters)
        x = np.zeros(problem.model.n_state)
        x[regulator.parameter_indices] = parameters
        derivative = problem.model.state_derivative(x, u_hover)[regulator.regulated]
        # hover: no drift of the regulated states, below 1e-9 tolerance units per second
        assert np.all(np.abs(derivative) / state_tolerances(problem)[regulator.regulated] < 1e-9)
        assert np.all(u_hover >= problem.model.control_lower) and np.all(u_hover <= problem.model.control_upper)
        assert k.shape == (problem.model.n_control, regulator.regulated.size)
        assert np.all(room > 0.0) and np.all(u_hover - room >= np.asarray(problem.model.control_lower) - 1e-12)
        # at the target itself the command is hover
        assert np.allclose(regulator(x), u_hover, rtol=0.0, atol=1e-12)


@pytest.mark.parametrize('name, horizon_s', [('quad-toc', 5.0), ('ssc-moc', 60.0), ('rwsc-moc', 60.0)])
def test_the_regulator_alone_brings_a_state_off_the_target_into_the_success_region(name, horizon_s):
    """From 1.2 tolerance units off in every group of states (position, velocity, attitude, rate; moving away from
    the target), at most 2.4 units in all, inside the radius where the handover lets it act alone, flown on the nonlinear
    model with the simulator's stepping. The horizon is a few times the slowest closed-loop time constant (QUAD
    about 0.5 s, the landers 5-10 s). TVR is left out here: 0.6 m/s sideways cannot be nulled within its 0.02°
    attitude tolerance in less than minutes (g θ_tol = 6e-4 m/s²); its test is the lingering landing below."""
    problem = get_problem(name)
    regulator = shared_regulator(problem=problem, control_rate_hz=RATE_HZ)
    x0 = np.zeros(problem.model.n_state)
    tolerances = state_tolerances(problem)
    groups = [g for g in problem.distance_groups if g]
    for group in groups:
        x0[list(group)] = 1.2 * tolerances[list(group)] / math.sqrt(len(group))
    x0[regulator.parameter_indices] = _upper_mass(problem, regulator)
    assert float(problem.tolerance_units_distance(x0)) == pytest.approx(1.2 * math.sqrt(len(groups)))
    assert not problem.in_success_region(x0)
    settings = LoopSettings(limits=problem.episode_limits)
    run = fly(problem=problem, policy=regulator, initial_state=x0, settings=settings)
    inside = [problem.in_success_region(s) for s in run.states]
    assert any(inside), f'{name}: the regulator never entered the success region (end: {run.end_reason})'
    assert run.times[int(np.argmax(inside))] < horizon_s
    assert np.all(np.isfinite(tolerances[regulator.regulated]))


def test_the_handover_is_the_network_outside_its_radius_the_regulator_inside_half_and_continuous_between():
    problem = get_problem('tvr-qc')
    calls = []

    def network(x):
        calls.append(x)
        return np.array([0.9, 0.1])

    policy = TerminalHandoverPolicy(policy=network, problem=problem, control_rate_hz=RATE_HZ, radius_tu=3.0)
    far = np.array([0.0, 40.0, 0.0, 0.0, 0.0, 0.0, 10000.0])  # 4 tolerance units up
    assert policy.weight(far) == 0.0 and np.array_equal(policy(far), np.array([0.9, 0.1]))
    near = np.array([0.0, 10.0, 0.0, 0.0, 0.0, 0.0, 10000.0])  # 1 unit: the regulator alone, the network not asked
    calls.clear()
    assert policy.weight(near) == 1.0 and np.array_equal(policy(near), policy.regulator(near)) and not calls
    # the blend is continuous: at 2.25 units a quarter of the regulator, across the outer edge no jump
    between = np.array([0.0, 22.5, 0.0, 0.0, 0.0, 0.0, 10000.0])
    assert policy.weight(between) == pytest.approx(0.5, abs=1e-12)
    edge_in, edge_out = (np.array([0.0, z, 0.0, 0.0, 0.0, 0.0, 10000.0]) for z in (29.999, 30.001))
    assert np.max(np.abs(policy(edge_in) - policy(edge_out))) < 1e-3


@pytest.mark.parametrize('radius', [0.0, -1.0, math.inf, math.nan])
def test_a_bad_radius_and_a_batch_of_states_are_clear_errors(radius):
    problem = get_problem('tvr-qc')
    with pytest.raises(ValueError, match='terminal radius'):
        TerminalHandoverPolicy(policy=lambda x: x, problem=problem, control_rate_hz=RATE_HZ, radius_tu=radius)
    with pytest.raises(ValueError, match='control rate'):
        TerminalRegulator(problem=problem, control_rate_hz=0.0)
    policy = TerminalHandoverPolicy(policy=lambda x: x, problem=problem, control_rate_hz=RATE_HZ, radius_tu=3.0)
    with pytest.raises(ValueError, match='one state'):
        policy(np.zeros((2, 7)))
    with pytest.raises(ValueError, match='settings of the dnn law'):
        make_policy(law='zem-zev', problem=get_problem('ssc-moc'), dnn=None, optimal=None, control_rate_hz=RATE_HZ,
                    terminal_radius_tu=3.0)


def test_a_tvr_qc_landing_that_lingers_by_the_target_enters_it_with_the_handover():
    """Landing 21 of ``lander evaluate --problem tvr-qc --seed 0`` (uniform A): the bare network comes within 2
    tolerance units at 44.7 s and lingers (attitude and rate about one unit off) until it enters at 118.4 s. From
    that state the regulator alone enters within 5 s (1.4 s measured); the whole landing with the handover at 3
    units enters before 60 s, for less control effort (the QC cost up to the entry)."""
    problem = get_problem('tvr-qc')
    x0 = draw_initial_states(problem_name='tvr-qc', n=22, seed=0)[21]
    dnn = load_policy(default_model_dir('tvr-qc'))
    policy = make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ,
                         terminal_radius_tu=3.0)
    assert isinstance(policy, TerminalHandoverPolicy)
    assert not keeps_landing_state(law='dnn')  # stateless: a guidance node needs no reset for it

    def entry(p, start):
        run = fly(problem=problem, policy=p, initial_state=start)
        inside = [problem.in_success_region(s) for s in run.states]
        assert any(inside)
        index = int(np.argmax(inside))
        cost = float(np.sum([problem.model.running_cost(u, problem.alpha) for u in run.controls[:index]]))
        return run, run.times[index], cost

    bare, bare_t, bare_cost = entry(dnn, x0)
    near = int(np.argmax(problem.tolerance_units_distance(np.asarray(bare.states)) < 2.0))
    assert bare_t - bare.times[near] > 60.0  # the lingering
    assert entry(policy.regulator, bare.states[near])[1] < 5.0
    _, handed_t, handed_cost = entry(policy, x0)
    assert handed_t < 60.0
    assert handed_cost < 0.75 * bare_cost


def test_the_hold_keeps_the_largest_share_reached_and_is_the_stateless_handover_until_then():
    """With ``hold`` the regulator's share never decreases over a landing (w_k = max(w_{k-1}, w(x_k))); before a
    share is reached, and with the hold off, the command is the stateless handover's, exactly; ``reset`` forgets."""
    problem = get_problem('tvr-qc')

    def network(x):
        return np.array([0.9, 0.1])

    states = [np.array([0.0, z, 0.0, 0.0, 0.0, 0.0, 10000.0]) for z in (40.0, 22.5, 10.0, 22.5, 40.0)]
    stateless = TerminalHandoverPolicy(policy=network, problem=problem, control_rate_hz=RATE_HZ, radius_tu=3.0)
    held = TerminalHandoverPolicy(policy=network, problem=problem, control_rate_hz=RATE_HZ, radius_tu=3.0,
                                  hold=True)
    off = TerminalHandoverPolicy(policy=network, problem=problem, control_rate_hz=RATE_HZ, radius_tu=3.0,
                                 hold=False)
    commands = [held(x) for x in states]
    for x, u in zip(states, [off(x) for x in states]):
        assert np.array_equal(u, stateless(x))  # the hold off: bit for bit the stateless handover
    assert np.array_equal(commands[0], stateless(states[0]))  # 4 units: nothing reached yet, the network
    assert np.array_equal(commands[1], stateless(states[1]))  # 2.25 units: half, as the stateless blend
    assert np.array_equal(commands[2], stateless.regulator(states[2]))  # 1 unit: the regulator alone
    for x, u in zip(states[3:], commands[3:]):  # back out at 2.25 and 4 units: still the regulator alone
        assert np.array_equal(u, stateless.regulator(x)) and held.held_weight == 1.0
    held.reset()
    assert held.held_weight == 0.0 and np.array_equal(held(states[0]), stateless(states[0]))


def test_make_policy_flies_the_hold_as_a_fresh_stateful_policy_and_refuses_it_without_a_radius():
    problem = get_problem('tvr-moc')
    dnn = load_policy(default_model_dir('tvr-moc'))
    policy = make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ,
                         terminal_radius_tu=3.0, terminal_hold=True)
    assert isinstance(policy, TerminalHandoverPolicy) and policy.hold
    assert not make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ,
                           terminal_radius_tu=3.0).hold  # off by default
    assert keeps_landing_state(law='dnn', terminal_radius_tu=3.0, terminal_hold=True)
    assert not keeps_landing_state(law='dnn', terminal_radius_tu=3.0)
    with pytest.raises(ValueError, match='terminal hold needs a terminal radius'):
        make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ, terminal_hold=True)


def test_a_tvr_moc_weak_engine_that_stops_below_the_target_climbs_back_in_with_the_hold():
    """TVR-MOC's dispersed misses (docs/robustness.md): landing 12 of ``bench/walk_start_dispersed.py --seed 0`` on an
    engine 1.5 % weaker than believed (the guidance shown the mass times 0.985) stops 17.7 m below the target; the
    regulator's climb back takes the state out of its radius and the network climbs away
    (``test_final_burn.py``). With the hold the regulator keeps its share and brings the vehicle into the success
    region; without the weak engine the hold's landing is the stateless one's (it never leaves the radius there)."""
    from lander_sim.integrator import Propagator

    problem = get_problem('tvr-moc')
    lower, upper = problem.walk_start_area
    x0 = np.random.default_rng(0).uniform(lower, upper, size=(20, problem.model.n_state))[12]
    dnn = load_policy(default_model_dir('tvr-moc'))
    step = Propagator(model=problem.model, duration=1.0 / RATE_HZ, physics_dt=0.001)

    def descend(policy, ratio):
        x, lowest, states = np.array(x0, dtype=float), math.inf, []
        for _ in range(30000):  # 300 s, the episode's limit
            shown = x.copy()
            shown[6] *= ratio
            x = step(x, problem.model.clip_control(np.asarray(policy(shown), dtype=float)))
            lowest = min(lowest, float(x[1]))
            states.append(x)
            if problem.in_success_region(x) or (lowest < 0.0 and x[1] > 100.0):  # in, or climbing away
                break
        return problem.in_success_region(x), lowest, np.array(states)

    def law(hold):
        return make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ,
                           terminal_radius_tu=3.0, terminal_hold=hold)

    landed, lowest, _ = descend(law(False), 0.985)
    assert not landed and lowest < -problem.tolerances.position_m
    landed, lowest, _ = descend(law(True), 0.985)
    assert landed and lowest < -problem.tolerances.position_m  # it stopped as low, and came back
    nominal, held = descend(law(False), 1.0), descend(law(True), 1.0)
    assert nominal[0] and held[0]
    assert np.array_equal(nominal[2], held[2])


def _tvr_state(x=0.0, z=0.0, vx=0.0, vz=0.0, theta_deg=0.0, omega_deg_s=0.0, mass=10000.0):
    return np.array([x, z, vx, vz, math.radians(theta_deg), math.radians(omega_deg_s), mass])


def test_the_reach_time_is_the_regulators_own_flight_through_the_simulator_stepping():
    """``reach_time`` (the regulator flown on the model, one RK4 step per control period, its gain at the mass
    shown) against the regulator flown by ``closed_loop.fly`` (ten 1 ms RK4 steps per period, its gain by mass
    bucket): the entry times agree within 0.2 s (measured: 0.00-0.10 s) for a state 1 m above the target rising at
    2.5 m/s and spinning at 0.036°/s (landing 162's first pass, the next test), one nearly stopped at the target with
    ω = 0.039°/s (landing 46's), one 35 m above it at rest; a lander 8 m up tilted 2° and turning at 0.2°/s (landing
    13's first pass) is in reach of neither within 60 s."""
    problem = get_problem('tvr-qc')
    regulator = shared_regulator(problem=problem, control_rate_hz=RATE_HZ)
    settings = LoopSettings(limits=problem.episode_limits)
    floor = problem.episode_limits.floor_altitude_m
    for state in (_tvr_state(x=0.17, z=1.08, vx=0.211, vz=2.476, theta_deg=-0.0272, omega_deg_s=-0.03646),
                  _tvr_state(x=-0.19, z=-0.19, vx=0.194, vz=-0.032, theta_deg=0.0276, omega_deg_s=-0.03871),
                  _tvr_state(z=35.0)):
        predicted = regulator.reach_time(state, horizon_s=60.0, floor_m=floor)
        run = fly(problem=problem, policy=regulator, initial_state=state, settings=settings)
        inside = [problem.in_success_region(s) for s in run.states]
        assert predicted is not None and any(inside)
        assert abs(predicted - run.times[int(np.argmax(inside))]) < 0.2
        assert regulator.reach_time(state, horizon_s=0.5 * predicted, floor_m=floor) is None  # the horizon bounds it
    tilted = _tvr_state(x=13.475, z=7.98, vx=1.191, vz=-0.046, theta_deg=-2.0453, omega_deg_s=-0.20573, mass=11000.0)
    assert regulator.reach_time(tilted, horizon_s=60.0, floor_m=floor) is None
    run = fly(problem=problem, policy=regulator, initial_state=tilted,
              settings=LoopSettings(limits=replace(problem.episode_limits, time_limit_s=60.0)))
    assert not any(problem.in_success_region(s) for s in run.states)


def test_the_reach_takes_the_first_receding_state_in_reach_and_keeps_it_and_is_off_bit_for_bit():
    """With the reach (15 s), approaching states are the stateless handover's, exactly, even where they are in reach;
    a receding state out of reach stays the network's; the first receding state in reach (20 m up rising at 1 m/s:
    the regulator lands it in 11.4 s) and every later one, 4 units away included, are the regulator's; ``reset``
    forgets. With the reach 0 every command is the stateless handover's, bit for bit."""
    problem = get_problem('tvr-qc')

    def network(x):
        return np.array([0.9, 0.1])

    stateless = TerminalHandoverPolicy(policy=network, problem=problem, control_rate_hz=RATE_HZ, radius_tu=3.0)
    reach = TerminalHandoverPolicy(policy=network, problem=problem, control_rate_hz=RATE_HZ, radius_tu=3.0,
                                   reach_horizon_s=15.0)
    off = TerminalHandoverPolicy(policy=network, problem=problem, control_rate_hz=RATE_HZ, radius_tu=3.0,
                                 reach_horizon_s=0.0)
    tilted = [_tvr_state(x=13.5, z=z, vx=1.2, theta_deg=-2.0, omega_deg_s=-0.2) for z in (8.0, 8.5)]
    approach = [_tvr_state(z=22.0, vz=-0.5), _tvr_state(z=21.0, vz=-0.5), _tvr_state(z=19.0, vz=0.5)]
    receding_in_reach, far = _tvr_state(z=20.0, vz=1.0), _tvr_state(z=40.0)
    floor = problem.episode_limits.floor_altitude_m
    assert reach.regulator.reach_time(approach[0], horizon_s=15.0, floor_m=floor) is not None  # in reach, approaching
    assert reach.regulator.reach_time(receding_in_reach, horizon_s=15.0, floor_m=floor) is not None
    assert 0.0 < reach.weight(receding_in_reach) < 1.0  # in the blend, not the regulator alone
    sequence = tilted + approach + [receding_in_reach, far]
    for x in sequence:
        assert np.array_equal(off(x), stateless(x))
    for x in tilted + approach:
        assert np.array_equal(reach(x), stateless(x)) and reach.reached_at is None
    for x in (receding_in_reach, far):
        assert np.array_equal(reach(x), stateless.regulator(x))
    assert np.array_equal(reach.reached_at, receding_in_reach)
    reach.reset()
    assert reach.reached_at is None and np.array_equal(reach(far), network(far))


def test_make_policy_flies_the_reach_as_a_stateful_policy_and_refuses_it_without_a_radius():
    problem = get_problem('tvr-qc')
    dnn = load_policy(default_model_dir('tvr-qc'))
    policy = make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ,
                         terminal_radius_tu=3.0, terminal_reach_s=15.0)
    assert isinstance(policy, TerminalHandoverPolicy) and policy.reach_horizon_s == 15.0 and policy.reach_receding
    assert keeps_landing_state(law='dnn', terminal_radius_tu=3.0, terminal_reach_s=15.0)
    assert not keeps_landing_state(law='dnn', terminal_radius_tu=3.0, terminal_reach_s=0.0)
    with pytest.raises(ValueError, match='terminal reach needs a terminal radius'):
        make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ, terminal_reach_s=15.0)
    for horizon in (-1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match='terminal reach'):
            TerminalHandoverPolicy(policy=dnn, problem=problem, control_rate_hz=RATE_HZ, radius_tu=3.0,
                                   reach_horizon_s=horizon)


def test_a_tvr_qc_landing_that_rises_past_the_target_and_climbs_away_lands_with_the_reach():
    """Landing 162 of ``lander evaluate --problem tvr-qc --seed 0`` (uniform A; bench/terminal_tail.py): the network
    brakes too hard and first comes within 10 tolerance units 1 m above the target rising at 2.5 m/s and spinning at
    0.036°/s (ten units, outside the 3-unit radius); it answers with 57-63 % thrust (twice hover) and climbs 1.8 km
    before it comes back (measured: 1784.6 m, in at 176.7 s with the radius alone, +226 % over the optimum). With
    the 15 s reach the regulator takes the landing from the first receding state and it enters within 15 s of that
    pass (measured 6.6 s) without rising above 10 m (measured 4.8 m), at less than half the cost to the entry
    (measured: +11.1 % over the optimum)."""
    problem = get_problem('tvr-qc')
    x0 = draw_initial_states(problem_name='tvr-qc', n=163, seed=0)[162]
    dnn = load_policy(default_model_dir('tvr-qc'))
    settings = LoopSettings(limits=problem.extended_limits(0))

    def landing(reach_s):
        options = {'terminal_reach_s': reach_s} if reach_s else {}
        policy = make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ,
                             terminal_radius_tu=3.0, **options)
        run = fly(problem=problem, policy=policy, initial_state=x0, settings=settings)
        distances = problem.tolerance_units_distance(run.states)
        inside = [problem.in_success_region(s) for s in run.states]
        assert any(inside)
        entry, near = int(np.argmax(inside)), int(np.argmax(distances < 10.0))
        cost = float(np.sum([problem.model.running_cost(u, problem.alpha) for u in run.controls[:entry]]))
        return run, near, entry, cost

    run, near, entry, radius_cost = landing(0.0)
    assert run.states[near, 3] > 2.0 and run.states[near, 1] < 5.0  # rising fast just above the target
    assert np.max(run.states[near:entry, 1]) > 1000.0  # the climb away
    run, near, entry, reach_cost = landing(15.0)
    assert run.times[entry] - run.times[near] < 15.0
    assert np.max(run.states[near:entry, 1]) < 10.0
    assert reach_cost < 0.5 * radius_cost


# SSC-MOC from A2 (landing 15 of ``lander evaluate --problem ssc-moc --n 100 --seed 0 --area A2``, 3,868 m up): the
# network's final burn stops 14.8 m below the target at 84 s, nearly at rest and starting to climb (RESULTS.md)
SSC_MOC_STOPPED_BELOW = np.array([2.32, -14.81, -0.02, 0.04, 10446.44])


def test_the_reach_tests_a_state_below_the_target_and_climbing_and_not_one_below_and_descending():
    """A state below the target's altitude and climbing is tested on its first call, receding or not: the regulator
    lands this one in under 15 s (measured 6.29 s), so it takes it for good; the same state descending is not tested
    on its first call (not receding yet, not climbing) and stays the stateless handover's, as does every state with
    the reach off."""
    problem = get_problem('ssc-moc')

    def network(x):
        return np.array([1.0, 0.0])

    def handover(reach_s):
        return TerminalHandoverPolicy(policy=network, problem=problem, control_rate_hz=RATE_HZ, radius_tu=3.0,
                                      reach_horizon_s=reach_s)

    climbing, descending, stateless = handover(15.0), handover(15.0), handover(0.0)
    down = SSC_MOC_STOPPED_BELOW * np.array([1.0, 1.0, 1.0, -1.0, 1.0])
    floor = problem.episode_limits.floor_altitude_m
    for x in (SSC_MOC_STOPPED_BELOW, down):
        assert climbing.regulator.reach_time(x, horizon_s=15.0, floor_m=floor) < 15.0  # both in reach
        assert climbing.weight(x) < 1.0  # in the blend (1.50 units), not the regulator alone
    assert np.array_equal(descending(down), stateless(down)) and descending.reached_at is None
    assert not np.array_equal(stateless(SSC_MOC_STOPPED_BELOW), stateless.regulator(SSC_MOC_STOPPED_BELOW))
    assert np.array_equal(climbing(SSC_MOC_STOPPED_BELOW), climbing.regulator(SSC_MOC_STOPPED_BELOW))
    assert np.array_equal(climbing.reached_at, SSC_MOC_STOPPED_BELOW)


def test_an_ssc_moc_final_burn_that_stops_below_the_target_lands_with_the_reach():
    """From SSC_MOC_STOPPED_BELOW with the shipped network: with the radius alone the network holds full thrust and
    climbs away (measured: 1.2 km up 31 s later, RESULTS.md); with the 15 s reach the regulator takes it at once and
    enters the success region within 15 s (measured 6.3 s) without rising 10 m above the target."""
    problem = get_problem('ssc-moc')
    dnn = load_policy(default_model_dir('ssc-moc'))
    settings = LoopSettings(limits=replace(problem.extended_limits(2), time_limit_s=40.0))

    def landing(reach_s):
        options = {'terminal_reach_s': reach_s} if reach_s else {}
        policy = make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ,
                             terminal_radius_tu=3.0, **options)
        return fly(problem=problem, policy=policy, initial_state=SSC_MOC_STOPPED_BELOW, settings=settings)

    run = landing(0.0)
    assert run.end_reason == 'time limit' and np.max(run.states[:, 1]) > 1000.0
    run = landing(15.0)
    inside = [problem.in_success_region(x) for x in run.states]
    assert run.end_reason == 'target' and run.times[int(np.argmax(inside))] < 15.0
    assert np.max(run.states[:, 1]) < 10.0


# the states the 15 s reach takes over (Bryson's regulator) on TVR-QC landings 162 and 144 of ``lander evaluate
# --problem tvr-qc --seed 0`` (uniform A; bench/terminal_tail.py): 0.5 m below the target rising at 1.1 m/s, ω 33
# tolerance units off; 2.9 m above it, θ 8.8 units and ω 11 units off
TVR_QC_TAKEN_OVER = (np.array([-0.248068, -0.509277, 0.713617, 1.083673, 0.000858159, -0.00231318, 7908.708]),
                     np.array([-1.254647, 2.867984, 0.189377, 0.084790, 0.00306605, -0.000780603, 8013.711]))


def test_the_attitude_pace_relaxes_the_angular_rate_weight_alone_and_is_off_bit_for_bit():
    """With the pace t_p the angular rate's weight is 1/max(τ_ω, τ_θ/t_p)² and every other weight, the hover control
    and the room are Bryson's; with the pace 0 the gain is the one without the option, bit for bit. A problem without
    an angular-rate tolerance, a negative pace and a pace without a radius are refused."""
    problem = get_problem('tvr-qc')
    plain = TerminalRegulator(problem=problem, control_rate_hz=RATE_HZ)
    off = TerminalRegulator(problem=problem, control_rate_hz=RATE_HZ, attitude_pace_s=0.0)
    paced = TerminalRegulator(problem=problem, control_rate_hz=RATE_HZ, attitude_pace_s=1.0)
    mass = _upper_mass(problem, plain)
    for a, b in zip(plain.gain(parameters=mass), off.gain(parameters=mass)):
        assert np.array_equal(a, b)
    angle, rate = math.radians(0.02), math.radians(0.004)
    expected = plain.state_weights.copy()
    expected[5] = 1.0 / angle ** 2  # τ_θ / 1 s = 0.02°/s > τ_ω = 0.004°/s
    assert np.allclose(paced.lqr_weights, expected, rtol=1e-12) and np.array_equal(paced.state_weights,
                                                                                   plain.state_weights)
    assert np.isclose(plain.lqr_weights[5], 1.0 / rate ** 2, rtol=1e-12)
    slow = TerminalRegulator(problem=problem, control_rate_hz=RATE_HZ, attitude_pace_s=10.0)
    assert np.array_equal(slow.lqr_weights, plain.lqr_weights)  # τ_θ / 10 s < τ_ω: Bryson's weight kept
    (hover, gain, room), (hover_p, gain_p, room_p) = plain.gain(parameters=mass), paced.gain(parameters=mass)
    assert np.array_equal(hover, hover_p) and np.array_equal(room, room_p) and not np.allclose(gain, gain_p)
    with pytest.raises(ValueError, match='angular-rate tolerance'):
        TerminalRegulator(problem=get_problem('quad-qc'), control_rate_hz=RATE_HZ, attitude_pace_s=1.0)
    with pytest.raises(ValueError, match='attitude pace'):
        TerminalRegulator(problem=problem, control_rate_hz=RATE_HZ, attitude_pace_s=-1.0)
    dnn = load_policy(default_model_dir('tvr-qc'))
    with pytest.raises(ValueError, match='terminal reach pace needs a terminal reach'):
        make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ,
                    terminal_radius_tu=3.0, terminal_reach_pace_s=1.0)
    with pytest.raises(ValueError, match='reach pace needs a terminal reach'):
        TerminalHandoverPolicy(policy=dnn, problem=problem, control_rate_hz=RATE_HZ, radius_tu=3.0, reach_pace_s=1.0)
    policy = make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ,
                         terminal_radius_tu=3.0, terminal_reach_s=15.0, terminal_reach_pace_s=1.0)
    assert policy.reach_regulator is shared_regulator(problem=problem, control_rate_hz=RATE_HZ, attitude_pace_s=1.0)
    assert policy.regulator is shared_regulator(problem=problem, control_rate_hz=RATE_HZ)  # the blend: Bryson's
    assert policy.regulator.attitude_pace_s == 0.0 and policy.reach_regulator.attitude_pace_s == 1.0
    plain = make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=RATE_HZ,
                        terminal_radius_tu=3.0, terminal_reach_s=15.0)
    assert plain.reach_regulator is plain.regulator


def test_the_reach_pace_flies_only_what_the_reach_takes_and_the_blend_is_bryson_s():
    """With the reach pace, a state the reach does not take is the handover without the pace's command, exactly (the
    blend keeps Bryson's regulator); the first receding state in reach is taken, and from then on the paced
    regulator flies."""
    problem = get_problem('tvr-qc')

    def network(x):
        return np.array([0.6, 0.0])

    paced = TerminalHandoverPolicy(policy=network, problem=problem, control_rate_hz=RATE_HZ, radius_tu=3.0,
                                   reach_horizon_s=15.0, reach_pace_s=1.0)
    plain = TerminalHandoverPolicy(policy=network, problem=problem, control_rate_hz=RATE_HZ, radius_tu=3.0,
                                   reach_horizon_s=15.0)
    approach = [_tvr_state(z=z, vz=-0.2) for z in (12.0, 8.0, 4.0, 1.0)]  # approaching: never tested
    for x in approach:
        assert np.array_equal(paced(x), plain(x)) and paced.reached_at is None
    receding = TVR_QC_TAKEN_OVER[0]  # rising 1.1 m/s, farther than the state before: receding
    assert paced.reach_regulator.reach_time(receding, horizon_s=15.0, floor_m=-100.0) is not None
    assert np.array_equal(paced(receding), paced.reach_regulator(receding))
    assert np.array_equal(paced.reached_at, receding)
    later = _tvr_state(z=1.0, vz=-0.1, theta_deg=0.05, omega_deg_s=0.01, mass=7900.0)
    assert np.array_equal(paced(later), paced.reach_regulator(later))
    assert not np.allclose(paced(later), paced.regulator(later), rtol=0.0, atol=1e-6)


def test_the_attitude_pace_lands_the_states_the_reach_takes_over_in_half_the_time():
    """The regulator alone from TVR_QC_TAKEN_OVER, flown by ``closed_loop.fly``: with Bryson's weights the attitude
    decays with τ_θ/τ_ω = 5 s and the entry takes 12 s or more (measured 15.0 and 13.3 s); with the 1 s pace it takes
    under 9 s (measured 8.2 and 4.2 s), on the same bounded control, without going 10 m above the target."""
    problem = get_problem('tvr-qc')
    settings = LoopSettings(limits=replace(problem.episode_limits, time_limit_s=40.0))

    def entry_s(pace_s, state):
        regulator = TerminalRegulator(problem=problem, control_rate_hz=RATE_HZ, attitude_pace_s=pace_s)
        run = fly(problem=problem, policy=regulator, initial_state=state, settings=settings)
        inside = [problem.in_success_region(s) for s in run.states]
        assert any(inside) and np.max(run.states[:, 1]) < 10.0
        return float(run.times[int(np.argmax(inside))])

    for state, bound_s in zip(TVR_QC_TAKEN_OVER, (9.0, 5.0)):
        bryson, paced = entry_s(0.0, state), entry_s(1.0, state)
        assert bryson > 12.0 and paced < bound_s and paced < 0.6 * bryson
