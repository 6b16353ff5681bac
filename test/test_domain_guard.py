"""The domain guard (``learning.domain_guard``): the TVR-MOC network flies the landings that start on its walks'
vertical descents, the TVR-QC network the ones that start off them.

Reference values: the distance is in the success tolerances of ``Problem.tolerances`` (TVR: 10 m, 0.7 m/s, 0.02°,
0.004°/s); the flights are ``closed_loop.fly`` from ``lander evaluate``'s first state of seed 0 (uniform in A),
which the TVR-MOC network alone, with its terminal regulator and reach, does not land (RESULTS.md, "TVR-MOC from
uniform A: the domain guard").
"""
from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

from lander_guidance.baselines.laws import make_policy
from lander_guidance.commands.common import add_fallback_option, fallback_options
from lander_guidance.learning.domain_guard import (DomainGuardPolicy, check_fallback, domain_distance_tu,
                                                   load_fallback, pinned_components)
from lander_guidance.learning.policy import PolicyLoadError, default_model_dir, load_policy
from lander_sim.problems import get_problem

TVR_MOC = get_problem('tvr-moc')
RATE_HZ = 100.0


def _constant(value: float):
    return lambda state: np.array([value, 0.0])


def test_tvr_walks_pin_the_lateral_states_and_the_other_problems_walks_none():
    names = TVR_MOC.model.state_names
    assert [names[i] for i in pinned_components(TVR_MOC)] == ['x', 'vx', 'theta', 'omega']
    for name in ('quad-qc', 'ssc-moc', 'rwsc-moc'):
        problem = get_problem(name)
        assert pinned_components(problem).size == 0
        with pytest.raises(ValueError, match='no domain to guard'):
            DomainGuardPolicy(primary=_constant(0.0), fallback=_constant(1.0), problem=problem, radius_tu=1.0,
                              control_rate_hz=RATE_HZ)


def test_the_distance_is_the_pinned_states_offset_in_tolerance_units():
    tolerances = TVR_MOC.tolerances
    state = np.array([0.0, 800.0, 0.0, -20.0, 0.0, 0.0, 10000.0])
    assert domain_distance_tu(problem=TVR_MOC, state=state) == 0.0
    state[0] = tolerances.position_m  # 1 unit of x; z, vz and m are free
    assert domain_distance_tu(problem=TVR_MOC, state=state) == pytest.approx(1.0, rel=1e-12)
    state[4] = -2.0 * tolerances.angle_rad
    assert domain_distance_tu(problem=TVR_MOC, state=state) == pytest.approx(math.sqrt(5.0), rel=1e-12)


def test_the_guard_decides_once_on_the_mean_state_of_its_window():
    """A window of 5 periods: the fallback flies the first 4, the 5th decides and is flown by the choice; states
    whose mean lies within the radius give the primary the landing for good, however far later states lie; a mean
    outside keeps the fallback."""
    x_unit = TVR_MOC.tolerances.position_m
    base = np.array([0.0, 800.0, 0.0, -20.0, 0.0, 0.0, 10000.0])
    guard = DomainGuardPolicy(primary=_constant(0.0), fallback=_constant(1.0), problem=TVR_MOC, radius_tu=0.5,
                              control_rate_hz=RATE_HZ, window_s=0.05)
    noisy = [base + [s * 2.0 * x_unit, 0, 0, 0, 0, 0, 0] for s in (1, -1, 1, -1, 0.5)]  # each 2 units; mean 0.2
    assert [guard(x)[0] for x in noisy] == [1.0] * 4 + [0.0]
    assert guard.chosen == 'primary' and guard.decided_at_tu == pytest.approx(0.2, rel=1e-9)
    assert guard(base + [10 * x_unit, 0, 0, 0, 0, 0, 0])[0] == 0.0
    guard.reset()
    away = base + [0.6 * x_unit, 0, 0, 0, 0, 0, 0]
    assert [guard(away)[0] for _ in range(5)] == [1.0] * 5
    assert guard.chosen == 'fallback' and guard(base)[0] == 1.0


def test_a_non_finite_state_is_left_out_of_the_mean_and_decides_nothing():
    base = np.array([0.0, 800.0, 0.0, -20.0, 0.0, 0.0, 10000.0])
    guard = DomainGuardPolicy(primary=_constant(0.0), fallback=_constant(1.0), problem=TVR_MOC, radius_tu=0.5,
                              control_rate_hz=RATE_HZ)  # window 0: the first (finite) state decides
    bad = base.copy()
    bad[0] = np.nan
    guard(bad)
    assert guard.chosen is None
    guard(base + [TVR_MOC.tolerances.position_m, 0, 0, 0, 0, 0, 0])
    assert guard.chosen == 'fallback' and guard.decided_at_tu == pytest.approx(1.0)


def test_a_fallback_of_another_model_or_none_at_all_is_refused():
    primary = load_policy(default_model_dir('tvr-moc'))
    assert tuple(load_fallback('tvr-qc', like=primary).state_columns) == tuple(primary.state_columns)
    with pytest.raises(ValueError, match='state_columns'):
        load_fallback('ssc-moc', like=primary)  # (x, z, vx, vz, m): not TVR's states
    with pytest.raises(PolicyLoadError, match='no such model directory'):
        load_fallback('/nonexistent/model', like=primary)
    with pytest.raises(ValueError, match='no domain to guard'):
        check_fallback(problem=get_problem('ssc-moc'), model='ssc-qc')
    with pytest.raises(ValueError, match='state_columns'):
        check_fallback(problem=TVR_MOC, model='quad-qc')
    with pytest.raises(ValueError, match='need a fallback model'):
        make_policy(law='dnn', problem=TVR_MOC, dnn=primary, optimal=None, control_rate_hz=RATE_HZ,
                    fallback_radius_tu=0.5)
    with pytest.raises(ValueError, match='settings of the dnn law'):
        make_policy(law='zem-zev', problem=TVR_MOC, dnn=None, optimal=None, control_rate_hz=RATE_HZ,
                    fallback_model='tvr-qc')


def test_the_command_line_gives_the_guard_to_the_dnn_law_and_refuses_a_radius_alone():
    parser = argparse.ArgumentParser()
    add_fallback_option(parser)
    assert fallback_options(parser.parse_args([])) == {}
    assert fallback_options(parser.parse_args(['--fallback-model', 'tvr-qc', '--fallback-radius', '0.5',
                                               '--fallback-window', '0.5'])) == {
        'fallback_model': 'tvr-qc', 'fallback_radius_tu': 0.5, 'fallback_window_s': 0.5}
    with pytest.raises(ValueError, match='need a --fallback-model'):
        fallback_options(parser.parse_args(['--fallback-radius', '0.5']))


def test_an_off_vertical_start_its_network_misses_lands_with_the_fallback_and_a_vertical_one_is_unchanged():
    """From ``lander evaluate``'s first state of seed 0 (0.8 tolerance units of lateral offset and 1.8 of attitude
    off the vertical descent) the TVR-MOC network with its regulator and reach misses (its attitude oscillation
    grows after the final burn starts); with the guard (radius 0.5, window 0.2 s) the TVR-QC network flies it
    and lands. From a vertical descent the guard gives the landing to the network: decided at the first state, the
    same flight to the last bit; decided after the window, which the TVR-QC network flies, a landing that costs
    within 0.3 % of the network's own (the window's 0.2 s of thrust; measured +0.11 %)."""
    from lander_guidance.evaluation.closed_loop import fly
    from lander_guidance.evaluation.metrics import evaluate_landing
    from lander_guidance.evaluation.offline import draw_initial_states

    network = load_policy(default_model_dir('tvr-moc'))
    terminal = dict(terminal_radius_tu=3.0, terminal_reach_s=15.0)
    guard = dict(fallback_model='tvr-qc', fallback_radius_tu=0.5, fallback_window_s=0.2)
    x0 = draw_initial_states(problem_name='tvr-moc', n=1, seed=0)[0]
    assert domain_distance_tu(problem=TVR_MOC, state=x0) > 1.0

    def flown(state, **options):
        policy = make_policy(law='dnn', problem=TVR_MOC, dnn=network, optimal=None, control_rate_hz=RATE_HZ,
                             **terminal, **options)
        run = fly(problem=TVR_MOC, policy=policy, initial_state=state)
        return run, evaluate_landing(problem=TVR_MOC, times=run.times, states=run.states, controls=run.controls)

    alone, alone_landing = flown(x0)
    guarded, guarded_landing = flown(x0, **guard)
    assert not alone_landing.success and guarded_landing.success
    vertical = x0.copy()
    vertical[pinned_components(TVR_MOC)] = 0.0
    plain, plain_landing = flown(vertical)
    kept, _ = flown(vertical, **{**guard, 'fallback_window_s': 0.0})
    np.testing.assert_array_equal(kept.states, plain.states)
    _, windowed = flown(vertical, **guard)
    assert plain_landing.success and windowed.success
    assert plain_landing.cost < windowed.cost < plain_landing.cost * 1.003
