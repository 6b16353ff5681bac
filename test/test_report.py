"""`lander report`: the trajectory and generalisation tables from real landings with the shipped model, beside the
paper's rows; summaries are kept per problem and area, so a second run evaluates nothing again."""
import json
import subprocess
import sys

import numpy as np

from lander_guidance.evaluation.figures import control_profiles, dnn_against_optimal
from lander_guidance.evaluation.report import PAPER_TRAJECTORY_TABLE, trajectory_table
from lander_guidance.learning.policy import default_model_dir, load_policy
from lander_guidance.optimal.solve import IndirectSolver
from lander_sim.problems import get_problem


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
    figures = tmp_path / 'figures'
    again = subprocess.run(command + ['--figures', '--figure-flights', '2', '--data', str(tmp_path / 'no_data')],
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert all(f'quad-qc {area}: kept' in again.stderr for area in ('A', 'A1', 'A2'))
    for name in ('quad_qc_dnn_vs_optimal.png', 'quad_qc_areas.png'):
        assert (figures / name).read_bytes()[:4] == b'\x89PNG'
    assert 'quad-qc: no control profiles' in again.stderr and not (figures / 'quad_qc_control_profiles.png').exists()
    empty = subprocess.run(command + ['--study', str(tmp_path / 'no_study')], capture_output=True, text=True,
                           timeout=300)
    assert empty.returncode == 2 and 'no study cells' in empty.stderr


def test_dnn_against_optimal_follows_the_extremal_with_the_shipped_quad_model():
    """The figure's data from the default state: the extremal ends at the target (its accepted solve's final-state
    error is below 1e-6), and the shipped network on the extremal's states is within a few times its validation MAE
    (u1 0.0011, u2 0.0037, RESULTS.md) of u*; the DNN-driven flight reaches the target."""
    problem = get_problem('quad-qc')
    data = dnn_against_optimal(problem=problem, policy=load_policy(default_model_dir('quad-qc')),
                               solver=IndirectSolver(problem=problem), initial_state=problem.default_initial_state)
    assert np.allclose(data.optimal_states[0], problem.default_initial_state)
    assert np.max(np.abs(data.optimal_states[-1])) < 1e-5  # the quad's target is the origin of all five states
    mae = np.mean(np.abs(data.predicted_controls - data.optimal_controls), axis=0)
    assert mae[0] < 0.02 and mae[1] < 0.05, mae
    assert data.end_reason == 'target' and data.dnn_controls.shape == (len(data.dnn_times) - 1, 2)


def test_control_profiles_split_the_pairs_by_trajectory():
    times = np.array([0.0, 0.5, 0.0, 0.2, 0.4, 0.0])
    controls = np.arange(12.0).reshape(6, 2)
    trajectory = np.array([3, 3, 7, 7, 7, 9])
    profiles = control_profiles(times=times, controls=controls, trajectory=trajectory, count=2)
    assert [len(t) for t, _ in profiles] == [2, 3]
    np.testing.assert_array_equal(profiles[1][1], controls[2:5])


def test_after_the_target_the_shipped_quad_model_hovers_at_its_weight():
    """Physics reference: a vehicle that stays near the target with v -> 0 must thrust its weight on average,
    c1 u1 / (m g) = 1 (quad: m = 1 kg, c1 = 20 N); the run is observed for the whole hold."""
    from lander_guidance.evaluation.after_target import fly_and_hold, measure_after_target, thrust_to_weight
    from lander_guidance.learning.policy import default_model_dir, load_policy
    from lander_sim.problems import get_problem

    problem = get_problem('quad-qc')
    run = fly_and_hold(problem=problem, policy=load_policy(default_model_dir('quad-qc')),
                       initial_state=problem.default_initial_state, hold_s=5.0)
    figures = measure_after_target(problem=problem, run=run)
    assert figures.entered_at_s is not None and abs(figures.observed_s - 5.0) < 0.02
    tail = run.times[:-1] > run.times[-1] - 2.0  # the last 2 s, once the approach transient is over
    ratio = thrust_to_weight(problem=problem, states=run.states[:-1][tail], controls=run.controls[tail])
    assert abs(ratio.mean() - 1.0) < 0.01
    assert figures.position_error_max_m < 1.0 and figures.mass_spent_kg is None
    assert 0.0 <= figures.held_s <= figures.observed_s


def test_held_time_ends_when_the_state_first_leaves_the_tolerances():
    import numpy as np

    from lander_guidance.evaluation.after_target import measure_after_target
    from lander_guidance.evaluation.closed_loop import LoopRun
    from lander_sim.problems import get_problem

    problem = get_problem('quad-qc')
    x = np.array([0.0, 0.05, 0.0, 0.0, 0.0])  # 5 cm above the target: inside
    far = np.array([0.0, 0.5, 0.0, 0.0, 0.0])  # 50 cm: outside
    states = np.array([far, x, x, x, far, x])
    run = LoopRun(times=np.arange(6) * 0.5, states=states, controls=np.full((5, 2), [0.4905, 0.0]),
                  end_reason='target')
    figures = measure_after_target(problem=problem, run=run)
    assert figures.entered_at_s == 0.5 and figures.held_s == 1.5 and figures.observed_s == 2.0
    assert abs(figures.thrust_to_weight_mean - 1.0) < 1e-3 and figures.position_error_max_m == 0.5
