"""`lander solve`: one JSON object with the figures of the solve, for every problem; clear errors on bad
input. `lander verify`: the solved share and the direct-method gap as JSON. Values that begin with a minus
are taken the plain way (`--x0 -3,10,...`)."""
import argparse
import json
import subprocess
import sys

import numpy as np
import pytest

from lander_guidance.cli import build_parser, main, parse_arguments
from lander_guidance.commands.common import attach_negative_values
from lander_sim.problems import PROBLEMS, get_problem


def _lander(*args, timeout=120):
    return subprocess.run([sys.executable, '-m', 'lander_guidance.cli', *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope='module')
def quad_qc_solve() -> dict:
    result = _lander('solve', '--problem', 'quad-qc', '--x0', '1,10,0,0,0.1', '--json')
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def test_solve_prints_one_json_object(quad_qc_solve):
    summary = quad_qc_solve
    for key in ('converged', 'tf', 'cost', 'lambda0', 'final_state_error', 'max_abs_hamiltonian'):
        assert key in summary
    assert summary['converged'] is True and len(summary['lambda0']) == 5
    assert summary['final_state_error'] < 1e-6 and summary['max_abs_hamiltonian'] < 1e-6
    # hover-free descent from 10 m: t_f between free fall (1.43 s) and a slow 1 m/s descent (10 s)
    assert 1.43 < summary['tf'] < 10.0


def test_solve_takes_a_negative_first_value_the_plain_way(quad_qc_solve):
    """QUAD is symmetric under x, vx, θ -> -x, -vx, -θ (with u2 -> -u2; the target x = 0 and the cost are even
    in them): the mirrored start gives the same t_f and cost and the mirrored costates λx, λvx, λθ. Measured:
    equal to 1e-14 relative; 1e-8 leaves room for Newton's last step."""
    result = _lander('solve', '--problem', 'quad-qc', '--x0', '-1,10,0,0,-0.1', '--json')
    assert result.returncode == 0, result.stderr
    mirrored = json.loads(result.stdout)
    assert mirrored['converged'] is True and mirrored['rejected_because'] is None
    assert mirrored['tf'] == pytest.approx(quad_qc_solve['tf'], rel=1e-8)
    assert mirrored['cost'] == pytest.approx(quad_qc_solve['cost'], rel=1e-8)
    flip = np.array([-1.0, 1.0, -1.0, 1.0, -1.0])
    np.testing.assert_allclose(mirrored['lambda0'], flip * np.array(quad_qc_solve['lambda0']), rtol=1e-8,
                               atol=1e-8 * np.max(np.abs(quad_qc_solve['lambda0'])))


@pytest.mark.parametrize('x0, message', [
    ('1,10,0,0', 'needs 5 values'),
    ('1,10,zero,0,0', 'comma-separated numbers'),
    ('-1,10,zero,0,0', 'comma-separated numbers'),
    ('1,10,nan,0,0', 'finite'),
    ('1,100,0,0,0', 'outside the initialization area'),
    ('-1,100,0,0,0', 'outside the initialization area'),
])
def test_solve_refuses_bad_initial_states(x0, message):
    result = _lander('solve', '--problem', 'quad-qc', '--x0', x0, '--json', timeout=60)
    assert result.returncode == 2
    assert message in result.stderr and result.stdout == ''


def test_unknown_problem_is_refused():
    result = _lander('solve', '--problem', 'quad-xx', '--x0', '1,10,0,0,0', timeout=60)
    assert result.returncode != 0 and 'invalid choice' in result.stderr


def test_evaluate_prints_the_trajectory_table_row_as_json():
    result = _lander('evaluate', '--problem', 'quad-qc', '--n', '6', '--seed', '4', '--workers', '2', '--json',
                     '--no-arc-structures', timeout=300)
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary['n'] == 6
    assert summary['arc_structures'] is False  # recorded with the summary (QUAD has no singular-arc law anyway)
    assert 0.0 <= summary['success_rate'] <= 1.0
    assert summary['success_rate'] >= 5 / 6  # the shipped model lands (RESULTS.md: 1000 landings)
    assert 0.0 <= summary['optimality_error'] < 0.05
    for key in ('distance_r', 'distance_v', 'distance_theta_deg'):
        assert summary[key] >= 0.0


def test_evaluate_refuses_a_missing_model(tmp_path):
    result = _lander('evaluate', '--problem', 'quad-qc', '--model', str(tmp_path / 'none'), '--n', '2', '--json',
                     timeout=60)
    assert result.returncode == 2 and 'lander evaluate' in result.stderr


def _walk_start_centre(problem) -> str:
    lower, upper = problem.walk_start_area
    return ','.join(repr(float(v)) for v in (lower + upper) / 2)


@pytest.mark.parametrize('name', list(PROBLEMS))
def test_solve_works_for_every_problem(name, capsys):
    """From the centre of the walk-start area (inside A; TVR: a vertical descent), every problem is
    solved and accepted; a mass-optimal landing reports its thrust switches, inside (0, t_f). Run in this
    process (its kernels compiled once for the session; ``quad_qc_solve`` runs the command as a process)."""
    problem = get_problem(name)
    status = main(['solve', '--problem', name, f'--x0={_walk_start_centre(problem)}', '--json'])
    printed = capsys.readouterr()
    assert status == 0, printed.err
    summary = json.loads(printed.out)
    assert summary['problem'] == name and summary['alpha'] == problem.alpha
    assert summary['converged'] is True and summary['rejected_because'] is None
    assert summary['final_state_error'] < 1e-6 and summary['max_abs_hamiltonian'] < 1e-6
    assert summary['transversality_error'] < 1e-6
    assert 0.0 < summary['tf'] < problem.episode_limits.time_limit_s
    assert len(summary['lambda0']) == problem.model.n_state
    switches = summary['switching_times']
    if name.endswith('-moc'):
        assert switches and any(switch['control'] == 'u1' for switch in switches)
        for switch in switches:
            assert 0.0 < switch['time_s'] < summary['tf']
            if switch['control'] == 'u1':
                assert {switch['before'], switch['after']} == {0.0, 1.0}


def test_verify_reports_the_solved_share_and_the_direct_gap():
    result = _lander('verify', '--problem', 'ssc-qc', '--n', '3', '--direct', '1', timeout=300)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report['problem'] == 'ssc-qc' and report['attempts'] == 3
    assert report['solved_share'] == 1.0 and report['accepted'] == 3 and report['rejected'] == 0
    assert report['direct_failures'] == 0 and len(report['direct_relative_cost_gaps']) == 1
    assert report['direct_max_abs_gap'] < 0.01
    for key in ('max_final_state_error', 'max_abs_hamiltonian', 'max_transversality_error',
                'reference_max_final_state_error', 'reference_max_abs_hamiltonian'):
        assert report[key] < 1e-6, key


@pytest.mark.parametrize('argv, expected', [
    (['solve', '--x0', '-3,10,0.5,-0.5,0.1'], ['solve', '--x0=-3,10,0.5,-0.5,0.1']),
    (['run', '--x0', '-.5,10,0,0,0', '--json'], ['run', '--x0=-.5,10,0,0,0', '--json']),
    (['train', '--near-target-weight', '-1e-3'], ['train', '--near-target-weight=-1e-3']),
    (['solve', '--x0=-3,10,0,0,0'], ['solve', '--x0=-3,10,0,0,0']),  # already attached
    (['solve', '--x0', '--json'], ['solve', '--x0', '--json']),  # an option follows, not a value
    (['solve', '--x0', '-h'], ['solve', '--x0', '-h']),
    (['run', '--', '--x0', '-3,1'], ['run', '--', '--x0', '-3,1']),  # after '--': left alone
    (['solve', '--x0'], ['solve', '--x0']),
])
def test_attach_negative_values(argv, expected):
    assert attach_negative_values(argv) == expected


@pytest.mark.parametrize('command, option', [('solve', '--x0'), ('run', '--x0')])  # the state options
def test_every_state_option_takes_a_leading_minus_the_plain_way(command, option):
    state = '-3.66,9.66,-0.04,0.70,0.09'  # x < 0, as for half of A
    args = parse_arguments([command, '--problem', 'quad-qc', option, state])
    assert getattr(args, option.lstrip('-').replace('-', '_')) == state


def test_every_option_that_takes_a_value_takes_one_with_a_leading_minus(capsys):
    """Numbers and lists of numbers alike: argparse never answers 'expected one argument' for `-1.5,2`
    (an option's own type may still refuse the value: an int, a choice)."""
    subparsers = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    checked = 0
    for name, parser in subparsers.choices.items():
        for action in parser._actions:
            if not action.option_strings or action.nargs == 0 or action.dest == 'help':
                continue
            assert action.nargs is None, f'{name} {action.option_strings}: one value per option is assumed'
            try:
                parse_arguments([name, action.option_strings[0], '-1.5,2'])
            except SystemExit:
                pass
            error = capsys.readouterr().err
            assert 'expected one argument' not in error, (name, action.option_strings, error)
            checked += 1
    assert checked > 50  # every subcommand's options were reached
