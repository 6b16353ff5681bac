"""Dataset generation: content, self-description, integrity, and an exact resume after a kill."""
import logging
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from lander_guidance.data.generate import generate_dataset
from lander_guidance.data.store import DatasetError, read_attrs, read_split
from lander_guidance.data.walks import WalkSettings
from lander_sim.problems import get_problem

# long enough (12 walks) that the killed run below cannot finish inside its random kill window
ARGS = dict(problem='quad-qc', trajectories=40, validation_trajectories=8, seed=3)
SETTINGS = WalkSettings(max_length=4)
PROBLEM = get_problem('quad-qc')


@pytest.fixture(scope='module')
def reference(tmp_path_factory):
    """An uninterrupted run, one worker."""
    path = tmp_path_factory.mktemp('ref') / 'ref.h5'
    return generate_dataset(out=path, workers=1, settings=SETTINGS, progress=False, **ARGS)


def test_dataset_content_and_description(reference):
    attrs = read_attrs(reference)
    assert attrs['problem'] == 'quad-qc' and attrs['seed'] == 3
    assert attrs['state_columns'] == ['x', 'z', 'vx', 'vz', 'theta']
    assert attrs['state_units'] == ['m', 'm', 'm/s', 'm/s', 'rad']
    assert attrs['control_columns'] == ['u1', 'u2'] and attrs['code_version'].startswith('0.1.0')
    assert attrs['generator']['eta'] == 0.02
    train, validation = read_split(reference, 'train'), read_split(reference, 'validation')
    assert train.n_trajectories == 40 and validation.n_trajectories == 8
    assert train.n_pairs == 4000 and np.array_equal(np.unique(train.trajectory), np.arange(40))
    # 100 pairs per trajectory, uniform in time from 0, t_f / 100 apart
    for tid in (0, 39):
        times = train.time[train.trajectory == tid]
        np.testing.assert_allclose(np.diff(times), train.trajectories['final_time'][tid] / 100, rtol=1e-12)
    # walks: consecutive initial states differ by at most η times the range of A per variable
    steps = np.abs(np.diff(train.trajectories['initial_state'], axis=0))
    same_walk = np.diff(train.trajectories['walk']) == 0
    span = np.array(PROBLEM.model.initial_area_upper) - np.array(PROBLEM.model.initial_area_lower)
    assert np.all(steps[same_walk] <= 0.02 * span + 1e-12)
    assert np.all(train.control >= np.array(PROBLEM.model.control_lower))
    # validation walks are independent of the training ones
    assert not np.isin(validation.trajectories['initial_state'][:, 0], train.trajectories['initial_state'][:, 0]).any()


def test_a_killed_run_resumes_to_exactly_the_uninterrupted_dataset(reference, tmp_path):
    out = tmp_path / 'resumed.h5'
    parts = tmp_path / 'resumed.h5.parts'
    command = [sys.executable, '-m', 'lander_guidance.cli', 'generate', '--problem', 'quad-qc',
               '--trajectories', '40', '--validation-trajectories', '8', '--seed', '3', '--walk-length', '4',
               '--workers', '2', '--out', str(out), '--no-progress']
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(parts.glob('train_walk*.npz'))) < 2:
        time.sleep(0.05)
    time.sleep(np.random.default_rng().uniform(0.0, 0.5))  # a random moment after the first walks landed
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    assert not out.exists(), 'the run was meant to be cut before the end'
    saved = len(list(parts.glob('*_walk*.npz')))
    assert saved >= 2
    resumed = generate_dataset(out=out, workers=2, settings=SETTINGS, progress=False, **ARGS)
    for split in ('train', 'validation'):
        a, b = read_split(reference, split), read_split(resumed, split)
        for name in ('state', 'control', 'time', 'trajectory'):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        for name, values in a.trajectories.items():
            np.testing.assert_array_equal(values, b.trajectories[name])
    assert not parts.exists()


def test_a_corrupt_or_truncated_file_is_refused(reference, tmp_path):
    corrupt = tmp_path / 'corrupt.h5'
    corrupt.write_bytes(reference.read_bytes())
    with h5py.File(corrupt, 'r+') as f:
        f['train/control'][5, 0] += 0.25
    with pytest.raises(DatasetError, match='checksum'):
        read_split(corrupt, 'train')
    truncated = tmp_path / 'truncated.h5'
    truncated.write_bytes(reference.read_bytes()[:2000])
    with pytest.raises(DatasetError):
        read_split(truncated, 'train')
    with pytest.raises(DatasetError, match='no such'):
        read_split(tmp_path / 'missing.h5')


SMALL = dict(problem='quad-qc', trajectories=6, validation_trajectories=2, seed=5)
SMALL_SETTINGS = WalkSettings(max_length=3)


def _assert_same_splits(a_path, b_path):
    for split in ('train', 'validation'):
        with h5py.File(a_path, 'r') as a, h5py.File(b_path, 'r') as b:
            assert a[split].attrs['sha256'] == b[split].attrs['sha256']
        a, b = read_split(a_path, split), read_split(b_path, split)
        for name in ('state', 'control', 'time', 'trajectory'):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        assert a.trajectories.keys() == b.trajectories.keys()
        for name, values in a.trajectories.items():
            np.testing.assert_array_equal(values, b.trajectories[name])


def test_a_dask_cluster_gives_exactly_the_dataset_of_the_local_pool(tmp_path):
    distributed = pytest.importorskip('distributed')
    local = generate_dataset(out=tmp_path / 'local.h5', workers=2, settings=SMALL_SETTINGS, progress=False, **SMALL)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=logging.ERROR) as cluster:
        remote = generate_dataset(out=tmp_path / 'dask.h5', scheduler=cluster.scheduler_address,
                                  settings=SMALL_SETTINGS, progress=False, **SMALL)
        assert not cluster.scheduler.tasks  # the client is closed and nothing is left on the cluster
    _assert_same_splits(local, remote)
    assert read_attrs(remote)['generator']['backend_this_run']['kind'] == 'dask'
    assert read_attrs(local)['generator']['backend_this_run'] == {'kind': 'local processes', 'workers': 2}
    assert not (tmp_path / 'dask.h5.parts').exists()


def test_an_unreachable_scheduler_is_a_clear_error(tmp_path, capsys):
    from lander_guidance.cli import main

    out = tmp_path / 'never.h5'
    started = time.monotonic()
    code = main(['generate', '--problem', 'quad-qc', '--trajectories', '2', '--out', str(out), '--no-progress',
                 '--scheduler', 'tcp://127.0.0.1:9'])
    assert code == 2 and time.monotonic() - started < 30
    error = capsys.readouterr().err
    assert 'lander generate: cannot connect to the Dask scheduler' in error and 'tcp://127.0.0.1:9' in error
    assert not out.exists() and not (tmp_path / 'never.h5.parts').exists()
    assert main(['generate', '--problem', 'quad-qc', '--trajectories', '2', '--out', str(out), '--workers', '2',
                 '--scheduler', 'tcp://127.0.0.1:9']) == 2
    assert '--scheduler' in capsys.readouterr().err


class _RecordingSolver:
    """The real solver, with a record of how each solve was allowed to fall back."""

    def __init__(self, solver):
        self._solver = solver
        self.calls = []

    def __getattr__(self, name):
        return getattr(self._solver, name)

    def solve(self, **kwargs):
        self.calls.append({key: kwargs.get(key) for key in ('previous', 'fallback', 'homotopy')})
        return self._solver.solve(**kwargs)


@pytest.mark.parametrize('rescue, fallback, homotopy', [('none', False, False), ('cold', True, False),
                                                         ('cold-and-homotopy', True, True)])
def test_the_walk_retries_a_failed_warm_step_as_its_rescue_setting_says(rescue, fallback, homotopy):
    from lander_guidance.data.walks import random_walk
    from lander_guidance.optimal.solve import IndirectSolver

    solver = _RecordingSolver(IndirectSolver(problem=get_problem('ssc-qc')))
    result = random_walk(solver=solver, rng=np.random.default_rng(4),
                         settings=WalkSettings(max_length=3, rescue=rescue))
    warm = [call for call in solver.calls if call['previous'] is not None]
    assert len(result.trajectories) >= 2 and warm
    assert all(call['fallback'] is fallback and call['homotopy'] is homotopy for call in warm)
    if rescue == 'none':
        assert result.rescued == 0 and result.rescue_seconds == 0.0


def test_an_unknown_rescue_setting_is_refused():
    with pytest.raises(ValueError, match='rescue must be one of'):
        WalkSettings(rescue='always')


def test_walks_of_an_extended_area_start_and_stay_in_it():
    """With area_level 2 the walks start uniformly in the whole of A2 (Problem.extended_area) and end when
    they leave it, not A: the states of 6 short SSC-QC walks lie in A2, and some outside A."""
    from lander_guidance.data.walks import random_walk
    from lander_guidance.optimal.solve import IndirectSolver

    problem = get_problem('ssc-qc')
    lower, upper = problem.extended_area(2)
    solver = IndirectSolver(problem=problem)
    rng = np.random.default_rng(11)
    states = np.array([solution.initial_state for _ in range(6) for solution in
                       random_walk(solver=solver, rng=rng,
                                   settings=WalkSettings(max_length=2, area_level=2)).trajectories])
    assert len(states) >= 6
    assert np.all(states >= lower) and np.all(states <= upper)
    assert not all(problem.model.in_initial_area(state) for state in states)
    with pytest.raises(ValueError, match='area_level'):
        WalkSettings(area_level=-1)
