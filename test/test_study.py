"""The architecture study (``lander study``): its cells, parameter counts, resumption and tables."""
from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np
import pytest

from lander_guidance.data.store import Split, write_dataset
from lander_guidance.learning import study
from lander_guidance.learning.study import (ARCHITECTURES, PAPER_DEPTH, StudyBudget, StudyCell, StudyError,
                                            dataset_path, depth_table, load_cells, nonlinearity_table,
                                            parameter_count, run_study, study_cells)
from lander_sim.problems import get_problem

STUDY_PROBLEMS = ('quad-qc', 'ssc-moc', 'rwsc-moc')


def smooth_control(model, states: np.ndarray) -> np.ndarray:
    """A known smooth u(x) in the control bounds: each control a tanh of a fixed mix of the scaled states."""
    lower, upper = np.array(model.initial_area_lower), np.array(model.initial_area_upper)
    scaled = 2.0 * (states - lower) / np.where(upper > lower, upper - lower, 1.0) - 1.0
    mix = np.cos(np.arange(model.n_state * model.n_control).reshape(model.n_control, model.n_state))
    lo, hi = np.array(model.control_lower), np.array(model.control_upper)
    lo, hi = np.where(np.isfinite(lo), lo, -1.0), np.where(np.isfinite(hi), hi, 1.0)
    return lo + (hi - lo) * 0.5 * (1.0 + np.tanh(scaled @ mix.T))


def write_synthetic(data_dir, problem_name: str, *, n_trajectories: int = 40, per_trajectory: int = 10) -> None:
    problem = get_problem(problem_name)
    model = problem.model
    rng = np.random.default_rng(len(problem_name))

    def split(n_traj: int, first: int) -> Split:
        n = n_traj * per_trajectory
        state = rng.uniform(model.initial_area_lower, model.initial_area_upper, size=(n, model.n_state))
        return Split(state=state, control=smooth_control(model, state), time=np.zeros(n),
                     trajectory=np.repeat(np.arange(first, first + n_traj), per_trajectory))

    attrs = {'problem': problem.name, 'model': model.name, 'state_columns': list(model.state_names),
             'control_columns': list(model.control_names), 'seed': 0, 'code_version': 'test'}
    write_dataset(dataset_path(data_dir, problem_name), attrs=attrs,
                  splits={'train': split(n_trajectories, 0), 'validation': split(10, n_trajectories)})


def test_parameter_counts_are_the_papers():
    """The paper's depth table ("#weights", 5 inputs) counts L - 1 hidden layers for its "L × U"; its footnote:
    6 inputs add U."""
    for layers, units in ARCHITECTURES:
        assert parameter_count(n_inputs=5, hidden_layers=layers - 1, units=units) == PAPER_DEPTH[layers, units][0]
        assert (parameter_count(n_inputs=6, hidden_layers=layers - 1, units=units)
                == PAPER_DEPTH[layers, units][0] + units)


def test_cells_of_the_two_tables():
    nonlinearity, depth = study_cells('nonlinearity'), study_cells('depth')
    # the paper's six activation pairs and the three softplus ones, for four controls
    assert len(nonlinearity) == 9 * 4 and len(depth) == 9 * 4
    assert sum(cell.hidden == 'softplus' for cell in nonlinearity) == 3 * 4
    # the depth table's 5 × 32 row is the nonlinearity table's ReLU-bounded / ReLU-tanh column
    assert {cell for cell in depth if (cell.hidden_layers, cell.units) == (4, 32)} <= set(nonlinearity)
    assert len(set(nonlinearity) | set(depth)) == 36 + 36 - 4
    assert len({cell.name for cell in nonlinearity + depth}) == 68
    with pytest.raises(StudyError, match='unknown table'):
        study_cells('width')


def test_study_trains_resumes_and_writes_the_tables(tmp_path, monkeypatch):
    for name in STUDY_PROBLEMS:
        write_synthetic(tmp_path / 'data', name)
    budget = StudyBudget(train_trajectories=30, max_epochs=15, seed=1)
    seen = []
    records = run_study(tables=['nonlinearity'], data_dir=tmp_path / 'data', out_dir=tmp_path / 'study',
                        budget=budget, on_cell=lambda cell, record, done, total: seen.append((done, total)))
    assert len(records) == 36 and seen[-1] == (36, 36)
    cells = load_cells(tmp_path / 'study', budget=budget)
    assert set(cells) == set(study_cells('nonlinearity'))
    for cell, record in records.items():
        model = get_problem(cell.problem).model
        assert record['budget'] == asdict(budget)
        assert record['n_fit_pairs'] < 30 * 10 and record['n_validation_pairs'] == 100
        # the fitted network beats the best constant (the median) on the validation split
        data = study._cell_data(path=dataset_path(tmp_path / 'data', cell.problem), problem=cell.problem,
                                budget=budget)
        target = data['val_u'][:, model.control_names.index(cell.control)]
        assert record['validation_mae'] < np.mean(np.abs(target - np.median(target))), cell.name

    # resumed: nothing is trained again; a different budget trains again
    def no_training(**kwargs):
        raise AssertionError('a kept cell was trained again')

    monkeypatch.setattr(study, 'train_cell', no_training)
    assert run_study(tables=['nonlinearity'], data_dir=tmp_path / 'data', out_dir=tmp_path / 'study',
                     budget=budget) == records
    with pytest.raises(AssertionError, match='trained again'):
        run_study(tables=['nonlinearity'], data_dir=tmp_path / 'data', out_dir=tmp_path / 'study',
                  budget=StudyBudget(train_trajectories=30, max_epochs=16, seed=1))

    table = nonlinearity_table(records)
    rwsc_u1 = records[StudyCell(problem='rwsc-moc', control='u1', hidden_layers=4, units=32, hidden='relu',
                                output='bounded')]
    newtons = rwsc_u1['validation_mae'] * get_problem('rwsc-moc').model.parameters['c1_N']
    assert f'{newtons:.1f}' in table and 'RWSC-MOC u1 [N]' in table  # the paper gives RWSC-MOC u1 in N
    assert '304.8' in table and '0.0321' in table  # the paper's values beside ours
    assert '| s-t | s-l | s-b |' in table and table.count('| – | – | – |') == 4  # no softplus in the paper
    depth = depth_table(records)
    assert depth.count('| ours |') == 9 and depth.count('| – | – | – | – |') == 8  # only 5 × 32 trained


def test_study_refuses_missing_data(tmp_path):
    with pytest.raises(StudyError, match='quad_qc.h5'):
        run_study(tables=['depth'], data_dir=tmp_path, out_dir=tmp_path / 'study',
                  budget=StudyBudget(train_trajectories=10, max_epochs=1))
    write_synthetic(tmp_path, 'quad-qc', n_trajectories=5)
    write_synthetic(tmp_path, 'ssc-moc', n_trajectories=5)
    write_synthetic(tmp_path, 'rwsc-moc', n_trajectories=5)
    with pytest.raises(ValueError, match='10 training trajectories asked for'):
        study.train_cell(cell=study_cells('depth')[0], data_path=dataset_path(tmp_path, 'quad-qc'),
                         budget=StudyBudget(train_trajectories=10, max_epochs=1))


def test_cell_files_are_json_records(tmp_path):
    write_synthetic(tmp_path / 'data', 'quad-qc', n_trajectories=20)
    cell = StudyCell(problem='quad-qc', control='u2', hidden_layers=1, units=8, hidden='relu', output='bounded')
    record = study.train_cell(cell=cell, data_path=dataset_path(tmp_path / 'data', 'quad-qc'),
                              budget=StudyBudget(train_trajectories=20, max_epochs=2))
    assert record['parameters'] == 5 * 8 + 8 + 8 + 1 and record['epochs'] == 2
    assert json.loads(json.dumps(record)) == record


def test_fit_cell_gives_the_network_of_the_record(tmp_path):
    """``fit_cell`` is ``train_cell`` with the network: the same record, and the network's own validation MAE is
    the record's (the network a measurement beyond the MAE is made on is the study's cell)."""
    from lander_guidance.data.store import read_split
    from lander_guidance.learning.train import validation_mae

    write_synthetic(tmp_path / 'data', 'quad-qc', n_trajectories=20)
    path = dataset_path(tmp_path / 'data', 'quad-qc')
    cell = StudyCell(problem='quad-qc', control='u2', hidden_layers=1, units=8, hidden='softplus', output='bounded')
    budget = StudyBudget(train_trajectories=20, max_epochs=2)
    net, record = study.fit_cell(cell=cell, data_path=path, budget=budget)
    again = study.train_cell(cell=cell, data_path=path, budget=budget)
    assert {k: v for k, v in record.items() if k != 'train_time_s'} == {
        k: v for k, v in again.items() if k != 'train_time_s'}
    validation = read_split(path, 'validation')
    assert validation_mae(net, validation.state, validation.control[:, 1], net.bounds) == record['validation_mae']


def test_smoothness_of_a_profile_along_its_trajectories():
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location('control_smoothness',
                                                  Path(__file__).parents[1] / 'bench' / 'control_smoothness.py')
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    # two trajectories, stored out of time order: a ramp 0 -> 1 (variation 1, no curvature) and 0, 1, 0, 1
    # (variation 3, second differences of 2)
    u = np.array([1.0, 0.0, 0.5, 1.0, 0.0, 1.0, 0.0])
    trajectory = np.array([0, 0, 0, 1, 1, 1, 1])
    time = np.array([2.0, 0.0, 1.0, 3.0, 0.0, 1.0, 2.0])
    result = bench.smoothness(u, trajectory, time)
    assert result['trajectories'] == 2
    assert result['total_variation'] == pytest.approx((1.0 + 3.0) / 2)
    assert result['mean_abs_second_difference'] == pytest.approx((0.0 + 2.0) / 2)
