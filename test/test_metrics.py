"""The paper's landing evaluation on runs whose answer is known: the optimal trajectory itself, and the same run
followed by a hover that drifts closer to the target (which must not change its optimality)."""
from dataclasses import replace

import numpy as np
import pytest

from lander_guidance.evaluation.metrics import evaluate_landing
from lander_guidance.optimal.shooting import MultipleShooting
from lander_guidance.optimal.solve import IndirectSolver
from lander_sim.problems import get_problem

PROBLEM = get_problem('quad-qc')


@pytest.fixture(scope='module')
def optimal_run():
    """The extremal from one state, and its dense trajectory on a grid of 1,500 steps (the solver's nodes,
    integrated with 150 steps per segment instead of the solver's own grid)."""
    solver = IndirectSolver(problem=PROBLEM)
    optimal = solver.solve(initial_state=np.array([2.0, 10.0, 0.3, -0.5, 0.1]))
    assert solver.criteria.rejects(optimal) is None
    fine = MultipleShooting(problem=PROBLEM, config=replace(solver.config, steps_per_segment=150))
    dense = fine.dense_trajectory(optimal)
    times, rows, _ = dense
    assert times.shape == (1501,)
    controls = fine.dense_controls(rows)[:-1]
    return optimal, dense, times, rows[:, :PROBLEM.model.n_state], controls


def test_the_optimal_trajectory_scores_zero_optimality_error(optimal_run):
    """Reference: the extremal's own samples, its controls held on its fine grid (1,500 steps): the run's cost
    is the optimal cost up to the same distance, to the rectangle rule's accuracy."""
    optimal, dense, times, states, controls = optimal_run
    evaluation = evaluate_landing(problem=PROBLEM, times=times, states=states, controls=controls,
                                  optimal=optimal, optimal_dense=dense)
    assert evaluation.success
    assert abs(evaluation.optimality_error) < 2e-3


def test_a_hover_after_the_entry_changes_the_distances_but_not_the_optimality(optimal_run):
    """2 s of hovering after the end, creeping towards the target: x_f moves (the distances shrink), the cost to
    the first entry, hence the optimality error, does not."""
    optimal, dense, times, states, controls = optimal_run
    cut = next(i for i, x in enumerate(states) if PROBLEM.in_success_region(x)) + 3  # just inside, not at 0
    times, states, controls = times[:cut + 1], states[:cut + 1], controls[:cut]
    before = evaluate_landing(problem=PROBLEM, times=times, states=states, controls=controls,
                              optimal=optimal, optimal_dense=dense)
    hover_times = times[-1] + np.arange(1, 201) * 0.01
    hover_states = np.repeat(states[-1:] * 0.0, 200, axis=0)
    hover_states[:, 1] = np.linspace(0.5 * before.distance_r, 0.001, 200)  # closer, down to 1 mm, at rest
    hover_controls = np.tile([PROBLEM.model.parameters['gravity_m_s2'] / PROBLEM.model.parameters['c1_N'], 0.0],
                             (200, 1))
    after = evaluate_landing(problem=PROBLEM, times=np.concatenate((times, hover_times)),
                             states=np.vstack((states, hover_states)),
                             controls=np.vstack((controls, hover_controls)), optimal=optimal, optimal_dense=dense)
    assert after.distance_r < before.distance_r
    assert after.optimality_error == pytest.approx(before.optimality_error, abs=1e-12)


def test_walk_initial_states_are_the_first_states_of_validation_trajectories(tmp_path):
    """``lander evaluate --states-from``: each drawn state is the t = 0 pair of one validation trajectory of
    the file, none twice, the same for the same seed; a file of another problem or too few trajectories is
    refused."""
    from lander_guidance.data.store import DatasetError, Split, write_dataset
    from lander_guidance.evaluation.offline import walk_initial_states

    model = get_problem('tvr-moc').model
    rng = np.random.default_rng(2)
    per, count = 5, 12
    state = rng.normal(size=(per * count, model.n_state))
    time = np.tile(np.arange(per, dtype=float), count)
    split = Split(state=state, control=rng.uniform(size=(per * count, model.n_control)), time=time,
                  trajectory=np.repeat(np.arange(100, 100 + count), per))
    attrs = {'problem': 'tvr-moc', 'model': model.name, 'state_columns': list(model.state_names),
             'control_columns': list(model.control_names), 'seed': 0, 'code_version': 'test'}
    path = write_dataset(tmp_path / 'tvr.h5', attrs=attrs, splits={'train': split, 'validation': split})
    drawn = walk_initial_states(path=path, problem_name='tvr-moc', n=7, seed=3)
    firsts = state[::per]
    matches = [int(np.flatnonzero(np.all(firsts == row, axis=1))[0]) for row in drawn]
    assert len(set(matches)) == 7
    np.testing.assert_array_equal(drawn, walk_initial_states(path=path, problem_name='tvr-moc', n=7, seed=3))
    with pytest.raises(DatasetError, match='not a dataset of tvr-qc'):
        walk_initial_states(path=path, problem_name='tvr-qc', n=2, seed=0)
    with pytest.raises(ValueError, match='12 validation trajectories'):
        walk_initial_states(path=path, problem_name='tvr-moc', n=13, seed=0)
