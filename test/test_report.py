"""`lander report`: the trajectory and generalisation tables from real landings with the shipped model, beside the
paper's rows; summaries are kept per problem and area, so a second run evaluates nothing again."""
import json
import subprocess
import sys

from lander_guidance.evaluation.report import PAPER_TRAJECTORY_TABLE, trajectory_table


def test_the_table_puts_each_evaluated_problem_above_the_paper_row():
    summary = {'n': 4, 'success_rate': 0.75, 'distance_r': 0.5, 'distance_v': 0.06, 'distance_theta_deg': 0.1,
               'distance_omega_deg_s': 0.002, 'optimality_error': 0.0031, 'optimality_error_median': 0.0025}
    lines = trajectory_table({'tvr-qc': summary}).splitlines()
    ours = next(i for i, line in enumerate(lines) if 'this project' in line)
    assert lines[ours].startswith('| **tvr-qc** |') and '**75.0 %**' in lines[ours]
    assert '**0.31 %** (median 0.25 %)' in lines[ours] and '| 0.002 |' in lines[ours]
    assert lines[ours + 1].startswith('| tvr-qc | paper | 99.0 %')
    assert sum('| paper |' in line for line in lines) == len(PAPER_TRAJECTORY_TABLE)


def test_lander_report_evaluates_once_and_resumes(tmp_path):
    command = [sys.executable, '-m', 'lander_guidance.cli', 'report', '--problems', 'quad-qc', '--n', '3',
               '--workers', '1', '--out', str(tmp_path), '--generalisation']
    first = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr
    summary = json.loads((tmp_path / 'trajectories' / 'quad-qc.json').read_text())
    assert summary['n'] == 3 and summary['problem'] == 'quad-qc' and 0.0 <= summary['success_rate'] <= 1.0
    row = next(line for line in (tmp_path / 'trajectory_table.md').read_text().splitlines() if 'this project' in line)
    assert f"**{100 * summary['success_rate']:.1f} %**" in row
    far = json.loads((tmp_path / 'trajectories' / 'quad-qc_A2.json').read_text())
    assert far['area'] == 'A2' and far['n'] == 3
    rows = [line for line in (tmp_path / 'generalisation_table.md').read_text().splitlines() if 'this project' in line]
    assert [row.split('|')[2].strip() for row in rows] == ['A1', 'A2']
    again = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0
    assert all(f'quad-qc {area}: kept' in again.stderr for area in ('A', 'A1', 'A2'))
