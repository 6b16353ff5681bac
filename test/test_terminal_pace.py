"""The terminal regulator's decay rate and the stall handover (``lander_guidance.learning.terminal``): off, each is
today's regulator and handover bit for bit; the decay rate puts every closed-loop eigenvalue within exp(−α T) and
lands a QUAD hovering above the target or flown past it sooner; the stall hands over a landing whose closest
approach stops improving, and only that one."""
from __future__ import annotations

import math

import numpy as np
import pytest

from lander_guidance.baselines.laws import keeps_landing_state, make_policy
from lander_guidance.learning.terminal import TerminalHandoverPolicy, TerminalRegulator
from lander_sim.problems import PROBLEMS, get_problem

RATE_HZ = 100.0
QUAD_HOVER_STALL = np.array([0.0, 0.212, 0.0, 0.0, 0.001])  # where the imitation network of QUAD-TOC hovers [SI]


@pytest.mark.parametrize('name', sorted(PROBLEMS))
def test_a_zero_decay_rate_is_the_plain_design_bit_for_bit(name):
    problem = get_problem(name)
    plain = TerminalRegulator(problem=problem, control_rate_hz=RATE_HZ)
    zero = TerminalRegulator(problem=problem, control_rate_hz=RATE_HZ, decay_rate_per_s=0.0)
    parameters = np.asarray(problem.model.initial_area_upper, dtype=float)[plain.parameter_indices]
    for a, b in zip(plain.gain(parameters=parameters), zero.gain(parameters=parameters)):
        assert a.tobytes() == b.tobytes()


@pytest.mark.parametrize('name, decay', [('quad-toc', 1.5), ('quad-toc', 5.0), ('ssc-qc', 0.2), ('rwsc-qc', 0.2)])
def test_the_decay_rate_puts_every_closed_loop_eigenvalue_within_its_bound(name, decay):
    problem = get_problem(name)
    regulator = TerminalRegulator(problem=problem, control_rate_hz=RATE_HZ, decay_rate_per_s=decay)
    plain = TerminalRegulator(problem=problem, control_rate_hz=RATE_HZ)
    parameters = np.asarray(problem.model.initial_area_upper, dtype=float)[regulator.parameter_indices]
    bound = math.exp(-decay / RATE_HZ)
    moduli = np.abs(regulator.closed_loop_eigenvalues(parameters=parameters))
    assert np.all(moduli <= bound * (1.0 + 1e-9))
    # the plain design has a slower mode: its slowest eigenvalue lies outside the bound
    assert np.max(np.abs(plain.closed_loop_eigenvalues(parameters=parameters))) > bound


def test_a_decay_rate_lands_the_quad_hovering_above_the_target_sooner():
    """On the model's dynamics at the control period, saturated: from the imitation network's QUAD-TOC hover (0.21 m
    above the target, at rest) the plain regulator enters the success region after 0.75 s (its slow mode, about
    1/s), with α = 1.5/s within 0.65 s (measured 0.77 and 0.63 s); from a state the network flies past the target
    in (3.5 cm off, 0.56 m/s sideways, landing 153 of seed 0) after 1.9 s, with α = 1.5/s within 1.1 s (measured
    1.97 and 1.04 s)."""
    problem = get_problem('quad-toc')
    plain = TerminalRegulator(problem=problem, control_rate_hz=RATE_HZ)
    fast = TerminalRegulator(problem=problem, control_rate_hz=RATE_HZ, decay_rate_per_s=1.5)
    past = np.array([0.035, -0.063, 0.564, -0.018, -0.033])
    for state, slow_after_s, fast_within_s in ((QUAD_HOVER_STALL, 0.75, 0.65), (past, 1.9, 1.1)):
        slow_s = plain.reach_time(state, horizon_s=5.0, floor_m=-1.0)
        fast_s = fast.reach_time(state, horizon_s=5.0, floor_m=-1.0)
        assert slow_s is not None and slow_s > slow_after_s
        assert fast_s is not None and fast_s <= fast_within_s


@pytest.mark.parametrize('bad', [-1.0, math.inf, math.nan])
def test_a_bad_decay_rate_or_stall_is_a_clear_error(bad):
    problem = get_problem('quad-toc')
    with pytest.raises(ValueError, match='decay rate'):
        TerminalRegulator(problem=problem, control_rate_hz=RATE_HZ, decay_rate_per_s=bad)
    with pytest.raises(ValueError, match='stall'):
        TerminalHandoverPolicy(policy=lambda x: x, problem=problem, control_rate_hz=RATE_HZ, radius_tu=1.0,
                               stall_s=bad, stall_radius_tu=3.0)
    with pytest.raises(ValueError, match='stall needs a positive radius'):
        TerminalHandoverPolicy(policy=lambda x: x, problem=problem, control_rate_hz=RATE_HZ, radius_tu=1.0,
                               stall_s=0.05, stall_radius_tu=0.0)


def _network(x):
    return np.array([0.3, -0.2])  # a fixed command, unlike the regulator's anywhere near the target


def test_the_stall_takes_a_hover_after_its_time_and_keeps_it_and_reset_forgets_it():
    problem = get_problem('quad-toc')
    policy = TerminalHandoverPolicy(policy=_network, problem=problem, control_rate_hz=RATE_HZ, radius_tu=1.0,
                                    stall_s=0.05, stall_radius_tu=3.0)
    # closing in: every tick 5 % nearer, from 2.9 tolerance units: the network's
    for k in range(10):
        x = QUAD_HOVER_STALL * (2.9 / 2.12) * 0.95 ** k
        assert np.array_equal(policy(x), _network(x))
    assert policy.reached_at is None
    # hovering: the closest approach no longer improves; the 5th tick without progress (0.05 s) hands over
    hover = QUAD_HOVER_STALL * (2.9 / 2.12) * 0.95 ** 9
    for _ in range(4):
        assert np.array_equal(policy(hover), _network(hover))
    command = policy(hover)
    assert policy.reached_at is not None and np.array_equal(command, policy.regulator(hover))
    far = QUAD_HOVER_STALL * 3.0  # kept outside the radius too
    assert np.array_equal(policy(far), policy.regulator(far))
    policy.reset()
    assert policy.reached_at is None and np.array_equal(policy(far), _network(far))


def test_the_stall_ignores_a_hover_outside_its_radius_and_inside_the_success_region():
    problem = get_problem('quad-toc')
    policy = TerminalHandoverPolicy(policy=_network, problem=problem, control_rate_hz=RATE_HZ, radius_tu=1.0,
                                    stall_s=0.05, stall_radius_tu=3.0)
    plain = TerminalHandoverPolicy(policy=_network, problem=problem, control_rate_hz=RATE_HZ, radius_tu=1.0)
    outside = QUAD_HOVER_STALL * 2.0  # 4.2 tolerance units
    inside = QUAD_HOVER_STALL * 0.4  # 0.85 tolerance units: landed (the radius's own blend acts there)
    for x in [outside] * 20 + [inside] * 20:
        assert np.array_equal(policy(x), plain(x))
    assert policy.reached_at is None


def test_without_the_new_options_the_handover_is_todays_bit_for_bit():
    problem = get_problem('quad-toc')
    rng = np.random.default_rng(0)
    states = [QUAD_HOVER_STALL * s + rng.normal(0.0, [0.05, 0.05, 0.05, 0.05, 0.01]) for s in rng.uniform(0, 2, 50)]
    today = make_policy(law='dnn', problem=problem, dnn=_network, optimal=None, control_rate_hz=RATE_HZ,
                        terminal_radius_tu=3.0)
    off = make_policy(law='dnn', problem=problem, dnn=_network, optimal=None, control_rate_hz=RATE_HZ,
                      terminal_radius_tu=3.0, terminal_decay_per_s=0.0, terminal_stall_s=0.0,
                      terminal_stall_radius_tu=0.0)
    for x in states:
        assert today(x).tobytes() == off(x).tobytes()


def test_make_policy_flies_the_stall_as_a_stateful_policy_and_refuses_it_without_a_radius():
    problem = get_problem('quad-toc')
    assert keeps_landing_state(law='dnn', terminal_radius_tu=1.0, terminal_stall_s=0.05)
    assert not keeps_landing_state(law='dnn', terminal_radius_tu=1.0)
    policy = make_policy(law='dnn', problem=problem, dnn=_network, optimal=None, control_rate_hz=RATE_HZ,
                         terminal_radius_tu=1.0, terminal_stall_s=0.05, terminal_stall_radius_tu=3.0,
                         terminal_decay_per_s=5.0)
    assert policy.stall_s == 0.05 and policy.regulator.decay_rate_per_s == 5.0
    for option in ({'terminal_stall_s': 0.05, 'terminal_stall_radius_tu': 3.0}, {'terminal_decay_per_s': 5.0}):
        with pytest.raises(ValueError, match='needs a terminal radius'):
            make_policy(law='dnn', problem=problem, dnn=_network, optimal=None, control_rate_hz=RATE_HZ, **option)


def test_the_evaluate_flags_give_the_decay_rate_and_the_stall_and_refuse_them_alone():
    import argparse

    from lander_guidance.commands.common import add_terminal_option, terminal_options

    parser = argparse.ArgumentParser()
    add_terminal_option(parser)
    args = parser.parse_args(['--terminal-radius', '1', '--terminal-decay', '1.5', '--terminal-stall', '0.03',
                              '--terminal-stall-radius', '10'])
    assert terminal_options(args) == {'terminal_radius_tu': 1.0, 'terminal_decay_per_s': 1.5,
                                      'terminal_stall_s': 0.03, 'terminal_stall_radius_tu': 10.0}
    assert terminal_options(parser.parse_args(['--terminal-radius', '3'])) == {'terminal_radius_tu': 3.0}
    for flags, message in ((['--terminal-decay', '1.5'], '--terminal-decay needs a --terminal-radius'),
                           (['--terminal-stall', '0.03', '--terminal-stall-radius', '10'],
                            '--terminal-stall needs a --terminal-radius'),
                           (['--terminal-radius', '1', '--terminal-stall', '0.03'], 'go together')):
        with pytest.raises(ValueError, match=message):
            terminal_options(parser.parse_args(flags))


@pytest.mark.parametrize('flag, value', [('--terminal-decay', '1.5'), ('--terminal-stall', '0.03')])
def test_under_dispersions_the_new_options_are_refused_not_ignored(flag, value):
    import argparse

    from lander_guidance.commands import campaign, robustness
    from lander_sim.dispersions import default_dispersions

    model = get_problem('quad-toc')
    for module in (robustness, campaign):
        parser = argparse.ArgumentParser()
        module.register(parser.add_subparsers())
        args = parser.parse_args([module.__name__.rsplit('.', 1)[1], '--problem', 'quad-toc', '--terminal-radius', '1',
                                  flag, value])
        with pytest.raises(ValueError, match='not yet under dispersions'):
            robustness.check_dnn_options(args=args, problem=model, dispersions=default_dispersions(model),
                                         levels=(1.0,), flown_instead=None)
