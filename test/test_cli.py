"""`lander solve`: one JSON object with the figures of the solve, for every problem; clear errors on bad
input. `lander verify`: the solved share and the direct-method gap as JSON."""
import json
import subprocess
import sys

import pytest

from lander_sim.problems import PROBLEMS, get_problem


def _lander(*args, timeout=120):
    return subprocess.run([sys.executable, '-m', 'lander_guidance.cli', *args], capture_output=True, text=True,
                          timeout=timeout)


def test_solve_prints_one_json_object():
    result = _lander('solve', '--problem', 'quad-qc', '--x0', '1,10,0,0,0.1', '--json')
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    for key in ('converged', 'tf', 'cost', 'lambda0', 'final_state_error', 'max_abs_hamiltonian'):
        assert key in summary
    assert summary['converged'] is True and len(summary['lambda0']) == 5
    assert summary['final_state_error'] < 1e-6 and summary['max_abs_hamiltonian'] < 1e-6
    # hover-free descent from 10 m: t_f between free fall (1.43 s) and a slow 1 m/s descent (10 s)
    assert 1.43 < summary['tf'] < 10.0


@pytest.mark.parametrize('x0, message', [
    ('1,10,0,0', 'needs 5 values'),
    ('1,10,zero,0,0', 'comma-separated numbers'),
    ('1,10,nan,0,0', 'finite'),
    ('1,100,0,0,0', 'outside the initialization area'),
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
def test_solve_works_for_every_problem(name):
    """From the centre of the walk-start area (inside A; TVR: a vertical descent), every problem is
    solved and accepted; a mass-optimal landing reports its thrust switches, inside (0, t_f)."""
    problem = get_problem(name)
    result = _lander('solve', '--problem', name, f'--x0={_walk_start_centre(problem)}', '--json', timeout=300)
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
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
