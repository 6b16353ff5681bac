"""Long jobs killed with SIGKILL resume: ``lander train`` loses at most the epoch in progress and ends with the model
of an uninterrupted run; ``lander study`` at most the epoch of the cell in progress; ``lander report`` at most the
landing in progress, and its worker processes do not outlive it. (``lander aggregate``: test_aggregation.py.)"""
from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from lander_guidance.learning.checkpoint import CheckpointError, checkpoint_dir
from lander_guidance.learning.policy import PolicyLoadError, load_policy
from lander_guidance.learning.train import train_policy
from test_learning import synthetic_dataset

REPO = Path(__file__).resolve().parents[1]
TRAIN = dict(layers=2, units=16, seed=3, max_epochs=20)
KILL_AFTER_EPOCH = 3


def _train_command(data: Path, out: Path) -> list[str]:
    return [sys.executable, '-m', 'lander_guidance.cli', 'train', '--problem', 'quad-qc', '--data', str(data),
            '--out', str(out), '--layers', str(TRAIN['layers']), '--units', str(TRAIN['units']),
            '--seed', str(TRAIN['seed']), '--max-epochs', str(TRAIN['max_epochs']), '--threads', '1',
            '--no-progress']


def _kill_when(command: list[str], ready, *, env: dict | None = None, timeout_s: float = 180.0) -> None:
    """Run ``command`` in a session of its own and SIGKILL the whole of it (the job and any worker process it
    started) as soon as ``ready()``; fails if it ends before."""
    process = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               start_new_session=True)
    deadline = time.monotonic() + timeout_s
    try:
        while not ready() and process.poll() is None:
            assert time.monotonic() < deadline, f'not ready within {timeout_s:g} s'
            time.sleep(0.02)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    assert process.returncode == -signal.SIGKILL, 'the job ended before it was killed: make it longer'


def _checkpointed_epoch(out: Path, name: str) -> int:
    path = checkpoint_dir(out) / f'{name}.pt'
    try:
        return int(torch.load(path, weights_only=True)['epoch'])
    except Exception:  # noqa: BLE001 (not written yet)
        return 0


def _weights(path: Path) -> dict:
    with np.load(path / 'weights.npz') as npz:
        return {key: npz[key] for key in npz.files}


def test_a_killed_training_resumes_from_its_last_epoch_to_the_uninterrupted_model(tmp_path):
    data = synthetic_dataset(tmp_path / 'data.h5', n_trajectories=150, per_trajectory=40)
    reference = train_policy(problem='quad-qc', data_path=data, out_dir=tmp_path / 'reference', progress=False,
                             threads=1, **TRAIN)
    assert not checkpoint_dir(reference.out_dir).exists()  # removed once the model is written
    out = tmp_path / 'model'
    env = {'PYTHONPATH': str(REPO), 'PATH': '/usr/bin:/bin'}
    _kill_when(_train_command(data, out), lambda: _checkpointed_epoch(out, 'u1') >= KILL_AFTER_EPOCH, env=env)
    killed_at = _checkpointed_epoch(out, 'u1')
    with pytest.raises(PolicyLoadError):
        load_policy(out)  # nothing half-written that loads

    resumed = subprocess.run(_train_command(data, out), env=env, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    policy = load_policy(out)
    meta = policy.metadata
    assert meta['resumed_from_epoch']['u1'] == killed_at >= KILL_AFTER_EPOCH
    assert meta['epochs'] == reference.epochs and not meta['interrupted']
    assert not checkpoint_dir(out).exists()
    # the same model as the uninterrupted run: same architecture, and the same weights (the optimiser, the
    # shuffling generator and the best weights so far are all restored; one thread, deterministic)
    expected = _weights(reference.out_dir)
    got = _weights(out)
    assert got.keys() == expected.keys()
    for key in expected:
        np.testing.assert_array_equal(got[key], expected[key], err_msg=key)
    for name, history in load_policy(reference.out_dir).metadata['history'].items():  # epoch by epoch, but time
        assert {k: v for k, v in meta['history'][name].items() if k != 'time_s'} == \
            {k: v for k, v in history.items() if k != 'time_s'}


def test_a_checkpoint_of_another_run_is_refused(tmp_path):
    data = synthetic_dataset(tmp_path / 'data.h5', n_trajectories=20, per_trajectory=10)
    out = tmp_path / 'model'
    checkpoint_dir(out).mkdir()
    (checkpoint_dir(out) / 'run.json').write_text('{"problem": "quad-qc", "preset": "paper"}')
    with pytest.raises(CheckpointError, match='another training run.*preset'):
        train_policy(problem='quad-qc', data_path=data, out_dir=out, progress=False, threads=1, layers=1, units=4,
                     max_epochs=1)


def _files(folder: Path, pattern: str) -> dict[str, tuple[int, bytes]]:
    return {path.name: (path.stat().st_mtime_ns, path.read_bytes()) for path in sorted(folder.glob(pattern))}


def _epoch_in_training(cells: Path) -> tuple[str, int] | None:
    """(cell name, epoch) of a cell checkpointed after an epoch and not finished; None when there is none."""
    for path in cells.glob('*.checkpoint/*.pt'):
        with contextlib.suppress(Exception):  # removed meanwhile (the cell finished)
            saved = torch.load(path, weights_only=True)
            if not saved['finished'] and saved['epoch'] >= 2:
                return path.parent.name.removesuffix('.checkpoint'), int(saved['epoch'])
    return None


def test_a_killed_study_resumes_losing_only_the_epoch_in_progress(tmp_path):
    """SIGKILL while a cell is between epochs (after >= 3 whole cells): the kept cells are not trained again, and the
    cell in training resumes from its last epoch to the record of an uninterrupted training of that cell (the
    reference: ``train_cell`` in this process, one thread; all but the wall time equal)."""
    from lander_guidance.learning.study import StudyBudget, StudyCell, dataset_path, train_cell
    from test_study import STUDY_PROBLEMS, write_synthetic
    for name in STUDY_PROBLEMS:  # 60 pairs a trajectory: an epoch lasts long enough to be caught between two
        write_synthetic(tmp_path / 'data', name, per_trajectory=60)
    out = tmp_path / 'study'
    cells = out / 'cells'
    command = [sys.executable, '-m', 'lander_guidance.cli', 'study', '--tables', 'nonlinearity', '--data',
               str(tmp_path / 'data'), '--out', str(out), '--train-trajectories', '30', '--max-epochs', '6',
               '--workers', '1']
    caught = []
    _kill_when(command, lambda: len(list(cells.glob('*.json'))) >= 3 and caught.append(_epoch_in_training(cells))
               is None and caught[-1] is not None)
    name = caught[-1][0]
    [network] = (cells / f'{name}.checkpoint').glob('*.pt')  # one network per cell
    killed_at = int(torch.load(network, weights_only=True)['epoch'])
    kept = _files(cells, '*.json')
    assert 3 <= len(kept) < 36 and f'{name}.json' not in kept
    assert all(json.loads(data)['cell'] for _, data in kept.values())  # whole records only (written, renamed)
    resumed = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    after = _files(cells, '*.json')
    assert len(after) == 36 and all(after[name] == kept[name] for name in kept)  # the kept cells not trained again
    assert f'[{len(kept) + 1}/36]' in resumed.stderr and '[1/36]' not in resumed.stderr
    assert (out / 'nonlinearity_table.md').is_file() and not list(cells.glob('*.checkpoint'))
    record = json.loads((cells / f'{name}.json').read_text())
    assert record['resumed_from_epoch'] == killed_at >= 2
    threads = torch.get_num_threads()
    try:
        reference = train_cell(cell=StudyCell(**record['cell']), budget=StudyBudget(**record['budget']),
                               data_path=dataset_path(tmp_path / 'data', record['cell']['problem']))
    finally:
        torch.set_num_threads(threads)
    assert reference['resumed_from_epoch'] == 0
    ignored = ('train_time_s', 'resumed_from_epoch')
    assert {k: v for k, v in record.items() if k not in ignored} == \
        json.loads(json.dumps({k: v for k, v in reference.items() if k not in ignored}))


def _live_group_members(group: int) -> list[int]:
    """The processes of process group ``group`` that still run (zombies left out), from /proc."""
    members = []
    for stat in Path('/proc').glob('[0-9]*/stat'):
        with contextlib.suppress(OSError):
            fields = stat.read_text().rsplit(')', 1)[1].split()  # after "pid (name)": state, ppid, pgrp, ...
            if int(fields[2]) == group and fields[0] != 'Z':
                members.append(int(stat.parent.name))
    return members


ORPHAN_EXIT_S = 3.0  # a worker polls its parent every 0.2 s (parallel.PARENT_POLL_S); the rest: a busy machine


def test_a_killed_report_resumes_losing_only_the_landing_in_progress_and_leaves_no_worker(tmp_path):
    """SIGKILL of the ``lander report`` process alone (not its group): its worker exits by itself, the finished
    landings are kept whole, and the resumed report flies only the others and writes the summary of an
    uninterrupted evaluation (the reference: ``evaluate_policy`` in this process, same seed)."""
    from lander_guidance.evaluation.offline import evaluate_policy
    from lander_guidance.learning.policy import default_model_dir

    n = 10
    command = [sys.executable, '-m', 'lander_guidance.cli', 'report', '--problems', 'quad-qc', '--n', str(n),
               '--workers', '1', '--out', str(tmp_path)]
    parts = tmp_path / 'trajectories' / 'quad-qc.parts'
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 180.0
        while len(list(parts.glob('0*.json'))) < 3 and process.poll() is None:
            assert time.monotonic() < deadline, 'three landings not done within 180 s'
            time.sleep(0.02)
        assert len(_live_group_members(process.pid)) >= 2  # the job and its worker
        process.kill()
        process.wait()
        assert process.returncode == -signal.SIGKILL, 'the report ended before it was killed: make it longer'
        deadline = time.monotonic() + ORPHAN_EXIT_S
        while _live_group_members(process.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _live_group_members(process.pid) == [], f'a worker outlived the killed report by {ORPHAN_EXIT_S} s'
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
    kept = {path.name: json.loads(path.read_text()) for path in parts.glob('0*.json')}  # whole records only
    assert 3 <= len(kept) < n and all('success' in record for record in kept.values())
    assert not (tmp_path / 'trajectories' / 'quad-qc.json').exists()

    resumed = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert f'{len(kept)} landings kept' in resumed.stderr
    assert f'| {len(kept)}/{n} ' in resumed.stderr and f'| 0/{n} ' not in resumed.stderr  # the progress bar
    assert not parts.exists()  # removed once the summary is written
    summary = json.loads((tmp_path / 'trajectories' / 'quad-qc.json').read_text())
    reference, _ = evaluate_policy(problem='quad-qc', model_dir=default_model_dir('quad-qc'), n=n, seed=0, workers=1,
                                   progress=False)
    assert summary == json.loads(json.dumps(reference, default=float))


def test_a_killed_report_resumes_with_the_sets_of_landings_not_yet_summarised(tmp_path):
    command = [sys.executable, '-m', 'lander_guidance.cli', 'report', '--problems', 'quad-qc', '--n', '2',
               '--workers', '1', '--out', str(tmp_path), '--areas', 'A,A1']
    summaries = tmp_path / 'trajectories'
    _kill_when(command, lambda: len(list(summaries.glob('*.json'))) >= 1)
    kept = _files(summaries, '*.json')
    assert len(kept) == 1
    resumed = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    after = _files(summaries, '*.json')
    assert sorted(after) == ['quad-qc.json', 'quad-qc_A1.json']
    assert all(after[name] == kept[name] for name in kept)  # not evaluated again
    assert resumed.stderr.count(': kept') == len(kept)
