"""The terminal regulator (``lander_guidance.learning.terminal``): hover holds the target on every model, the
closed loop is stable, the regulator alone brings a state a few tolerance units off into the success region on the
nonlinear model, and the handover leaves the network alone outside its radius."""
from __future__ import annotations

import math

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
