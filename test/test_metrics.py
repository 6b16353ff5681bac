"""The paper's landing evaluation on runs whose answer is known: the optimal trajectory itself, and the same run
followed by a hover that drifts closer to the target (which must not change its optimality)."""
import numpy as np
import pytest

from lander_guidance.evaluation.metrics import evaluate_landing
from lander_guidance.optimal.solve import IndirectSolver
from lander_guidance.problems import get_problem

PROBLEM = get_problem('quad-qc')


@pytest.fixture(scope='module')
def optimal_run():
    solver = IndirectSolver(problem=PROBLEM)
    optimal = solver.solve(initial_state=np.array([2.0, 10.0, 0.3, -0.5, 0.1]))
    assert solver.criteria.rejects(optimal) is None
    dense = solver.shooting.dense_trajectory(optimal)
    times, rows, _ = dense
    controls = solver.shooting.dense_controls(rows)[:-1]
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
