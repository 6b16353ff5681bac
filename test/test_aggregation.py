"""On-policy data aggregation: which flown states are picked, that a round labels them with the optimal control
(checked against a fresh cold solve) and appends them, checksummed, to its own group, and that a run killed
mid-round and started again gives the same file."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from lander_guidance.aggregation.labels import hover_control
from lander_guidance.aggregation.picking import (BEFORE_FAILURE, DEPARTURE, HOVER, NEAR_TARGET, REASONS, START,
                                                 PickSettings, pick_states)
from lander_guidance.aggregation.rounds import AggregateSettings, aggregate, round_starts
from lander_guidance.data.store import DatasetError, Split, aggregated_groups, append_group, read_split, write_dataset
from lander_guidance.evaluation.closed_loop import LoopSettings, fly
from lander_guidance.learning.policy import default_model_dir, load_policy
from lander_guidance.optimal.solve import IndirectSolver
from lander_sim.problems import get_problem

PROBLEM = get_problem('quad-qc')
MODEL = PROBLEM.model
REPO = Path(__file__).resolve().parents[1]
# a target that cannot hold (every landing within 1e-9 of the optimum), so that the round labels and trains
SETTINGS = AggregateSettings(flights=4, areas=('A',), epochs=1, picking=PickSettings(max_states=4),
                             optimality_max_target=1e-9)


def _flight(points: np.ndarray, dt: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """A synthetic flight through ``points`` (rows of x, z), straight segments, 0.01 s ticks, zero speed."""
    path = np.concatenate([np.linspace(a, b, 50, endpoint=False) for a, b in zip(points[:-1], points[1:])]
                          + [points[-1:]])
    states = np.zeros((len(path), MODEL.n_state))
    states[:, :2] = path
    return np.arange(len(path)) * dt, states


def test_a_failed_flight_is_picked_near_the_target_where_it_departs_and_before_the_failure():
    # it descends straight to 0.3 m above the target and hovers there (3 tolerance units), never entering
    times, states = _flight(np.array([[0.0, 10.0], [0.0, 0.3], [0.0, 0.3]]))
    optimal = (0.9 * times[:51], np.vstack([states[:50], np.zeros((1, MODEL.n_state))]))  # the same path, faster
    picks = pick_states(problem=PROBLEM, times=times, states=states, optimal=optimal, settings=PickSettings())
    reasons = {p.reason for p in picks}
    assert {NEAR_TARGET, DEPARTURE, BEFORE_FAILURE} <= reasons and HOVER not in reasons
    distance = PROBLEM.tolerance_units_distance(states)
    for pick in picks:
        if pick.reason == NEAR_TARGET:
            assert 1.0 < distance[pick.tick] <= 5.0
    gap = np.abs(states[:, 1] - np.interp(times, optimal[0], optimal[1][:, 1])) / 0.1  # tolerance units
    first = next(p.tick for p in picks if p.reason == DEPARTURE)
    assert gap[first] >= 1.0 and np.all(gap[:first] < 1.0)
    assert 0 not in [p.tick for p in picks] and len(picks) <= PickSettings().max_states
    assert [p.tick for p in picks] == sorted({p.tick for p in picks})


def test_a_successful_flight_gets_hover_pairs_inside_the_region_only():
    times, states = _flight(np.array([[0.0, 5.0], [0.0, 0.0], [0.0, 0.0]]))
    picks = pick_states(problem=PROBLEM, times=times, states=states, settings=PickSettings(hover_pairs=7))
    hover = [p.tick for p in picks if p.reason == HOVER]
    assert len(hover) == 7 and all(PROBLEM.in_success_region(states[t]) for t in hover)
    assert all(not PROBLEM.in_success_region(states[p.tick]) for p in picks if p.reason != HOVER)
    assert BEFORE_FAILURE not in {p.reason for p in picks}
    # hover: thrust equal to the weight (m g / c1), no pitch rate
    np.testing.assert_allclose(hover_control(MODEL, states[hover[0]]), [1.0 * 9.81 / 20.0, 0.0], rtol=1e-12)
    lander = get_problem('ssc-moc').model
    heavy = np.array([0.0, 0.0, 0.0, 0.0, 12000.0])  # 12 t: thrust 12 t x 1.6229 m/s2 / 44 kN
    np.testing.assert_allclose(hover_control(lander, heavy)[0], 12000.0 * 1.6229 / 44000.0, rtol=1e-12)


def _split(n: int, seed: int, columns: bool = True) -> Split:
    rng = np.random.default_rng(seed)
    state = rng.uniform(MODEL.initial_area_lower, MODEL.initial_area_upper, size=(n * 10, MODEL.n_state))
    table = {'initial_state': state[::10], 'costate0': np.zeros((n, 5)), 'final_time': np.ones(n),
             'cost': np.ones(n), 'walk': np.arange(n), 'step': np.zeros(n, dtype=np.int64)}
    if columns:
        table.update(tick=np.arange(n) * 7, reason=np.zeros(n, dtype=np.int64))
    return Split(state=state, control=np.zeros((n * 10, 2)), time=np.zeros(n * 10),
                 trajectory=np.repeat(np.arange(n), 10), trajectories=table)


def _dataset(path: Path) -> Path:
    attrs = {'problem': 'quad-qc', 'model': 'quad', 'state_columns': list(MODEL.state_names),
             'control_columns': list(MODEL.control_names), 'seed': 0, 'code_version': 'test'}
    return write_dataset(path, attrs=attrs, splits={'train': _split(30, 1, columns=False),
                                                    'validation': _split(4, 2, columns=False)})


def test_an_appended_group_is_checksummed_with_its_own_columns_and_never_added_twice(tmp_path):
    path = _dataset(tmp_path / 'data.h5')
    append_group(path, name='round_001', split=_split(3, 3), attrs={'round': 1, 'picking': {'max_states': 4}})
    groups = aggregated_groups(path)
    assert list(groups) == ['aggregated/round_001'] and groups['aggregated/round_001']['round'] == 1
    assert groups['aggregated/round_001']['picking'] == {'max_states': 4}
    np.testing.assert_array_equal(read_split(path, 'aggregated/round_001').trajectories['tick'], [0, 7, 14])
    with pytest.raises(DatasetError, match='already'):
        append_group(path, name='round_001', split=_split(3, 3), attrs={})
    with h5py.File(path, 'r+') as f:  # a changed pick column is caught like a changed pair
        f['aggregated/round_001/trajectories/tick'][1] = 8
    with pytest.raises(DatasetError, match='checksum'):
        read_split(path, 'aggregated/round_001')
    assert not path.with_name('data.h5.tmp').exists()


def _run(out: Path, data: Path) -> subprocess.Popen:
    command = [sys.executable, '-m', 'lander_guidance.cli', 'aggregate', '--problem', 'quad-qc',
               '--model', str(default_model_dir('quad-qc')), '--data', str(data), '--rounds', '1',
               '--flights', '4', '--areas', 'A', '--epochs', '1', '--workers', '1', '--threads', '1',
               '--optimality-target', '1e-9', '--picks-per-flight', '4',
               '--out', str(out), '--no-progress']
    return subprocess.Popen([*command], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True,
                            cwd=REPO)


@pytest.fixture(scope='module')
def reference(tmp_path_factory):
    """One uninterrupted round of 4 flights of the shipped QUAD-QC model, at most 4 picks per flight."""
    folder = tmp_path_factory.mktemp('aggregate')
    data = _dataset(folder / 'data.h5')
    result = aggregate(problem='quad-qc', model_dir=default_model_dir('quad-qc'), data_path=data, rounds=1,
                       out_dir=folder / 'out', seed=0, settings=SETTINGS, workers=1, progress=False, threads=1)
    return result, data


def test_a_round_labels_flown_states_with_the_optimal_control_and_trains_on_them(reference):
    result, data = reference
    dataset = result.out_dir / 'data.h5'
    group = read_split(dataset, 'aggregated/round_001')  # the checksum is verified on reading
    attrs = aggregated_groups(dataset)['aggregated/round_001']
    assert attrs['round'] == 1 and attrs['seed'] == 0 and attrs['model'] == str(default_model_dir('quad-qc'))
    assert attrs['reasons'] == list(REASONS) and len(attrs['model_sha256']) == 64
    record = result.rounds[0]
    assert record['trajectories_added'] == group.n_trajectories > 4 and record['flights']['flights'] == 4
    # the labelled states are states of the flights: fly the same starts again and find them at their ticks
    policy = load_policy(default_model_dir('quad-qc'))
    starts = round_starts(problem='quad-qc', areas=('A',), flights=4, seed=0, round_index=1)
    table = group.trajectories
    starts_rows = table['reason'] == REASONS.index(START)
    assert np.array_equal(starts_rows, table['tick'] == 0) and starts_rows.sum() == 4  # each flight's start once
    solver = IndirectSolver(problem=PROBLEM)
    checked = 0
    for k, (x0, level) in enumerate(starts):
        run = fly(problem=PROBLEM, policy=policy, initial_state=x0, settings=LoopSettings())
        for row in np.flatnonzero(table['walk'] == k):
            np.testing.assert_allclose(table['initial_state'][row], run.states[table['tick'][row]], rtol=0,
                                       atol=1e-12)
            first = np.flatnonzero(group.trajectory == row)[0]
            if REASONS[table['reason'][row]] == HOVER:
                assert PROBLEM.in_success_region(group.state[first])
                np.testing.assert_allclose(group.control[first], hover_control(MODEL, group.state[first]))
                continue
            if checked < 3 and table['tick'][row] > 0:  # an independent cold solve gives the same u*(0)
                fresh = solver.solve(initial_state=table['initial_state'][row])
                assert solver.criteria.rejects(fresh) is None
                np.testing.assert_allclose(group.control[first], fresh.controls[0], atol=1e-6)
                assert abs(table['final_time'][row] - fresh.final_time) < 1e-6
                checked += 1
    assert checked == 3
    trained = load_policy(result.out_dir / 'round_001' / 'model').metadata
    assert trained['training']['preset'] == 'finetune'
    assert trained['training']['hyperparameters']['init_model'] == str(default_model_dir('quad-qc'))
    assert trained['data']['n_aggregated_pairs'] == group.n_pairs
    assert result.final is not None and (result.out_dir / 'model' / 'model.json').exists()
    saved = json.loads((result.out_dir / 'aggregate.json').read_text())
    assert saved['rounds'][0]['flights'] == record['flights']


def test_a_killed_round_resumes_to_the_same_file(reference, tmp_path):
    result, data = reference
    out = tmp_path / 'out'
    process = _run(out, data)
    deadline = time.monotonic() + 240
    flights = out / 'round_001' / 'flights'
    while time.monotonic() < deadline and not (flights / 'flight_00001.npz').exists():
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    assert (flights / 'flight_00001.npz').exists(), 'the run did not get to its second flight'
    assert not (out / 'round_001' / 'model').exists(), 'the run was meant to be cut before training'
    resumed = _run(out, data)
    _, stderr = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, stderr.decode()[-2000:]
    with h5py.File(result.out_dir / 'data.h5', 'r') as a, h5py.File(out / 'data.h5', 'r') as b:
        assert a['aggregated/round_001'].attrs['sha256'] == b['aggregated/round_001'].attrs['sha256']
    again = json.loads((out / 'aggregate.json').read_text())
    assert again['rounds'][0]['flights']['success_rate'] == result.rounds[0]['flights']['success_rate']
    # a different request in the same directory is refused
    with pytest.raises(ValueError, match='another aggregation'):
        aggregate(problem='quad-qc', model_dir=default_model_dir('quad-qc'), data_path=data, rounds=1, out_dir=out,
                  seed=1, settings=SETTINGS, workers=1, progress=False)


def test_a_group_without_some_reasons_keeps_the_other_trajectories_whole_and_renumbered():
    from lander_guidance.aggregation.subset import without_reasons

    split = _split(5, 4)
    split.trajectories['reason'] = np.array([REASONS.index(r) for r in (NEAR_TARGET, START, HOVER, DEPARTURE,
                                                                        NEAR_TARGET)])
    kept = without_reasons(split, reasons=REASONS, drop=[NEAR_TARGET, HOVER])
    # rows 1 and 3 of the table stay, each with its 10 pairs, as trajectories 0 and 1
    assert kept.n_trajectories == 2 and kept.n_pairs == 20
    np.testing.assert_array_equal(kept.trajectory, np.repeat([0, 1], 10))
    np.testing.assert_array_equal(kept.state, np.vstack((split.state[10:20], split.state[30:40])))
    np.testing.assert_array_equal(kept.trajectories['tick'], split.trajectories['tick'][[1, 3]])
    assert [REASONS[r] for r in kept.trajectories['reason']] == [START, DEPARTURE]
    # dropping nothing gives the group back; an unknown reason is refused
    same = without_reasons(split, reasons=REASONS, drop=[])
    np.testing.assert_array_equal(same.trajectory, split.trajectory)
    np.testing.assert_array_equal(same.state, split.state)
    with pytest.raises(ValueError, match='unknown reasons'):
        without_reasons(split, reasons=REASONS, drop=['nearby'])
