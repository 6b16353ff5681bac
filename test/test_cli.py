"""`lander solve`: one JSON object with the figures of the solve; clear errors on bad input."""
import json
import subprocess
import sys

import pytest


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
                     timeout=300)
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary['n'] == 6
    assert 0.0 <= summary['success_rate'] <= 1.0
    assert summary['success_rate'] >= 5 / 6  # the shipped model lands (RESULTS.md: 1000 landings)
    assert 0.0 <= summary['optimality_error'] < 0.05
    for key in ('distance_r', 'distance_v', 'distance_theta_deg'):
        assert summary[key] >= 0.0


def test_evaluate_refuses_a_missing_model(tmp_path):
    result = _lander('evaluate', '--problem', 'quad-qc', '--model', str(tmp_path / 'none'), '--n', '2', '--json',
                     timeout=60)
    assert result.returncode == 2 and 'lander evaluate' in result.stderr
