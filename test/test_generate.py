"""Dataset generation: content, self-description, integrity, and an exact resume after a kill."""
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
from lander_guidance.problems import get_problem

ARGS = dict(problem='quad-qc', trajectories=14, validation_trajectories=4, seed=3)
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
    assert train.n_trajectories == 14 and validation.n_trajectories == 4
    assert train.n_pairs == 1400 and np.array_equal(np.unique(train.trajectory), np.arange(14))
    # 100 pairs per trajectory, uniform in time from 0, t_f / 100 apart
    for tid in (0, 13):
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
               '--trajectories', '14', '--validation-trajectories', '4', '--seed', '3', '--walk-length', '4',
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
