"""Dataset generation: random walks in parallel, resumable, assembled into one HDF5 file.

Walk w of split s is seeded by SeedSequence((seed, s, w)), so its content does not depend on which
worker runs it, when, or on which backend: a process pool on this machine (default) or the workers
of a Dask cluster (``scheduler``). A worker only computes: ``run_walk`` returns the walk's arrays and
this process saves each finished walk at once (write, then rename) under ``<out>.parts/``, so remote
workers need no shared file system. A run that is killed and started again, on either backend, skips
the walks already saved. The dataset takes whole walks in index order until the requested number of
trajectories, cutting the last one: an interrupted and resumed run gives exactly the file of an
uninterrupted run with the same seed.
"""
from __future__ import annotations

import json
import os
import shutil
import sys
import threading
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from lander_guidance.data.store import Split, write_dataset
from lander_guidance.data.walks import WalkSettings, random_walk
from lander_guidance.optimal.solve import IndirectSolver
from lander_guidance.parallel import open_backend
from lander_guidance.version import code_version
from lander_sim.problems import get_problem

SPLITS = {'train': 0, 'validation': 1}

_local = threading.local()  # one solver per thread and problem: a Dask worker may run walks in several threads


def _solver(problem_name: str) -> IndirectSolver:
    cache = getattr(_local, 'solvers', None)
    if cache is None:
        cache = _local.solvers = {}
    if problem_name not in cache:
        cache[problem_name] = IndirectSolver(problem=get_problem(problem_name))
    return cache[problem_name]


def run_walk(*, problem_name: str, seed: int, split_id: int, walk: int, settings: WalkSettings) -> dict:
    """Solve walk ``walk`` of split ``split_id``; no file is touched, so it runs on any machine.

    Returns ``{'walk', 'arrays', 'length', 'rejected', 'seconds'}``: ``arrays`` (name -> numpy array)
    is the content of the walk's part file.
    """
    from threadpoolctl import threadpool_limits

    started = time.perf_counter()
    rng = np.random.default_rng(np.random.SeedSequence((seed, split_id, walk)))
    # parallelism is across walks: a multi-threaded BLAS in every worker oversubscribes the cores (the
    # small LU solves of the shooting then ran 3.7x slower on QUAD-TOC with two workers)
    with threadpool_limits(limits=1):
        result = random_walk(solver=_solver(problem_name), rng=rng, settings=settings)
    arrays = {}
    sols = result.trajectories
    if sols:
        arrays['state'] = np.concatenate([s.states for s in sols])
        arrays['control'] = np.concatenate([s.controls for s in sols])
        arrays['time'] = np.concatenate([s.times for s in sols])
        arrays['step'] = np.concatenate([np.full(len(s.times), i) for i, s in enumerate(sols)])
        arrays['initial_state'] = np.array([s.initial_state for s in sols])
        arrays['costate0'] = np.array([s.costate0 for s in sols])
        arrays['final_time'] = np.array([s.final_time for s in sols])
        arrays['cost'] = np.array([s.cost for s in sols])
        arrays['table_step'] = np.arange(len(sols))
    arrays['rejected'] = np.array(result.rejected)
    arrays['rescued'] = np.array(result.rescued)
    arrays['end_reason'] = np.array(result.end_reason)
    return {'walk': walk, 'arrays': arrays, 'length': len(sols), 'rejected': int(result.rejected),
            'seconds': time.perf_counter() - started}


def _save_part(path: Path, arrays: dict) -> None:
    """Write a walk's part file atomically: a temporary name (not matching ``*_walk*.npz``), then rename."""
    tmp = path.with_name(path.name + '.tmp')
    with open(tmp, 'wb') as f:
        np.savez(f, **arrays)
    os.replace(tmp, path)


def _part_path(parts: Path, split: str, walk: int) -> Path:
    return parts / f'{split}_walk{walk:06d}.npz'


def _part_length(path: Path) -> int:
    with np.load(path, allow_pickle=False) as part:
        return int(part['final_time'].shape[0]) if 'final_time' in part else 0


def _generate_split(*, problem_name: str, split: str, trajectories: int, seed: int, backend,
                    settings: WalkSettings, parts: Path, progress) -> None:
    """Run walks of ``split`` until the prefix of walks 0..K holds ``trajectories`` trajectories."""
    split_id = SPLITS[split]
    lengths: dict[int, int] = {}
    walk = 0
    while _part_path(parts, split, walk).exists():
        lengths[walk] = _part_length(_part_path(parts, split, walk))
        walk += 1

    def prefix_total() -> int:
        total, w = 0, 0
        while w in lengths:
            total += lengths[w]
            w += 1
        return total

    def finished_total() -> int:  # for the progress bar: every finished walk, in order or not
        return min(sum(lengths.values()), trajectories)

    done = finished_total()
    progress.update(done)
    next_walk = walk
    pending: dict = {}
    try:
        while prefix_total() < trajectories:
            # keep every worker busy, two walks each, while the completed prefix is short of the target
            capacity = backend.capacity()
            while len(pending) < capacity:
                path = _part_path(parts, split, next_walk)
                if path.exists():
                    lengths[next_walk] = _part_length(path)
                else:
                    future = backend.submit(run_walk, problem_name=problem_name, seed=seed, split_id=split_id,
                                            walk=next_walk, settings=settings)
                    pending[future] = next_walk
                next_walk += 1
            for future in backend.wait_first(pending):
                walk_index = pending.pop(future)
                result = backend.result(future)
                _save_part(_part_path(parts, split, walk_index), result['arrays'])
                lengths[walk_index] = result['length']
            new_done = finished_total()
            progress.update(new_done - done)
            done = new_done
    finally:
        backend.cancel(list(pending))  # walks beyond the prefix are not needed (or the run is stopping)


def _assemble(*, parts: Path, split: str, trajectories: int) -> tuple[Split, dict]:
    """Whole walks in index order until ``trajectories``, the last one cut; trajectory ids renumbered."""
    pairs = {name: [] for name in ('state', 'control', 'time', 'trajectory')}
    table = {name: [] for name in ('initial_state', 'costate0', 'final_time', 'cost', 'walk', 'step')}
    rejected, rescued, taken, walk = 0, 0, 0, 0
    while taken < trajectories:
        with np.load(_part_path(parts, split, walk), allow_pickle=False) as part:
            rejected += int(part['rejected'])
            rescued += int(part['rescued']) if 'rescued' in part else 0
            length = int(part['final_time'].shape[0]) if 'final_time' in part else 0
            keep = min(length, trajectories - taken)
            if keep:
                mask = part['step'] < keep
                for name in ('state', 'control', 'time'):
                    pairs[name].append(part[name][mask])
                pairs['trajectory'].append(part['step'][mask] + taken)
                for name in ('initial_state', 'costate0', 'final_time', 'cost'):
                    table[name].append(part[name][:keep])
                table['walk'].append(np.full(keep, walk))
                table['step'].append(np.arange(keep))
                taken += keep
        walk += 1
    split_data = Split(
        **{name: np.concatenate(values) for name, values in pairs.items()},
        trajectories={name: np.concatenate(values) for name, values in table.items()},
    )
    split_data.trajectory = split_data.trajectory.astype(np.int64)
    return split_data, {'walks': walk, 'rejected_solves': rejected, 'rescued_warm_failures': rescued}


def generate_dataset(*, problem: str, trajectories: int, validation_trajectories: int, out: str | Path,
                     workers: int | None = None, seed: int = 0, settings: WalkSettings | None = None,
                     progress: bool = True, scheduler: str | None = None) -> Path:
    """Generate train and validation splits of ``problem`` into ``out`` (HDF5); resumable.

    The walks run in ``workers`` local processes (default: all cores) or, with ``scheduler`` (the
    address of a Dask scheduler, e.g. ``tcp://host:8786``), on that cluster's workers, which need
    ``lander_guidance`` (the same code) installed but no access to ``out``. The file does not depend
    on the backend, and a run started on one can be resumed on the other. ``ValueError`` for a bad
    request or a scheduler that cannot be reached.
    """
    from tqdm import tqdm

    problem_def = get_problem(problem)
    if trajectories < 1 or validation_trajectories < 0:
        raise ValueError('need at least one training trajectory and a non-negative validation count')
    if workers is not None and workers < 1:
        raise ValueError('workers must be positive')
    if workers is not None and scheduler is not None:
        raise ValueError('workers sets the local process pool; with a scheduler the cluster has its own workers')
    settings = settings or WalkSettings(rescue=problem_def.walk_rescue)
    out = Path(out)
    parts = out.with_name(out.name + '.parts')
    manifest = parts / 'manifest.json'
    request = {'problem': problem, 'seed': seed, 'settings': asdict(settings)}
    if manifest.exists() and json.loads(manifest.read_text()) != request:
        raise ValueError(f'{parts} holds walks of another request ({manifest.read_text()}); '
                         'remove it or use the same problem, seed and settings')
    backend = open_backend(workers=workers, scheduler=scheduler)  # before any file is written
    started = time.perf_counter()
    version = code_version()  # of the code the walks run (the checkout may change before the end)
    counts = {'train': trajectories, 'validation': validation_trajectories}
    failed = True
    try:
        backend_description = backend.describe()
        parts.mkdir(parents=True, exist_ok=True)
        manifest.write_text(json.dumps(request))
        for split, count in counts.items():
            if count == 0:
                continue
            with tqdm(total=count, desc=f'{problem} {split}', unit='traj', file=sys.stderr,
                      disable=not progress, smoothing=0.05) as bar:
                _generate_split(problem_name=problem, split=split, trajectories=count, seed=seed,
                                backend=backend, settings=settings, parts=parts, progress=bar)
        failed = False
    finally:
        backend.close(failed=failed)
    splits, stats = {}, {}
    for split, count in counts.items():
        if count:
            splits[split], stats[split] = _assemble(parts=parts, split=split, trajectories=count)
    model = problem_def.model
    area = problem_def.extended_area(settings.area_level)  # level 0: A itself
    attrs = {
        'problem': problem,
        'model': model.name,
        'model_parameters': model.parameters,
        'state_columns': list(model.state_names),
        'state_units': list(model.state_units),
        'control_columns': list(model.control_names),
        'control_units': list(model.control_units),
        'initial_area': {'lower': [float(v) for v in area[0]], 'upper': [float(v) for v in area[1]]},
        'seed': seed,
        'code_version': version,
        'generator': {'eta': settings.eta, 'max_walk_length': settings.max_length, 'rescue': settings.rescue,
                      'area_level': settings.area_level,
                      'pairs_per_trajectory': 100, 'pair_times': 't_i = i t_f / 100, i = 0..99',
                      'method': 'indirect multiple shooting, warm-started along random walks',
                      'walk_stats': stats, 'backend_this_run': backend_description,
                      'elapsed_s_this_run': time.perf_counter() - started},
    }
    path = write_dataset(out, attrs=attrs, splits=splits)
    shutil.rmtree(parts)
    return path
