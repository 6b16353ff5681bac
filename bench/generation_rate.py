"""Dataset generation rate: ``generate_dataset`` into a temporary directory, trajectories per second.

Prints the rate, the wall time, the walks taken, the rejected solves (from the dataset's attributes)
and the time 150,000 trajectories would take at that rate with the same workers. By default the numba
kernels are compiled in this process first (one cold solve, timed and reported apart): the worker
processes are forked from it and inherit them, so the rate is that of a long run, where each worker's
one-off compilation does not count. ``--cold-workers`` leaves that out (every worker compiles itself).

The dataset keeps whole walks in index order up to the count asked for, but the walks already handed to
the workers still run to the end: for a small count the computed trajectories can be several times the
kept ones. Each walk the workers finish is therefore also logged (its length and seconds), and the rate of
computed trajectories, the one that holds for a long run, is printed beside the end-to-end one. The log
needs the workers forked from this process (the default start method on Linux); elsewhere it stays empty.

    .venv/bin/python bench/generation_rate.py [--problem quad-qc] [--trajectories 200] [--workers 1]
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import tempfile
import time
from pathlib import Path

import numpy as np

TARGET_TRAJECTORIES = 150_000


def warm_up(problem_name: str, seed: int) -> float:
    """Compile the kernels of ``problem_name`` in this process (one cold solve); its seconds."""
    from lander_guidance.optimal.solve import IndirectSolver
    from lander_sim.problems import get_problem

    started = time.perf_counter()
    solver = IndirectSolver(problem=get_problem(problem_name))  # compiled kernels are cached per model
    lower, upper = solver.problem.walk_start_area
    solver.solve(initial_state=np.random.default_rng(seed).uniform(lower, upper))
    return time.perf_counter() - started


_LOG_ENV = 'GENERATION_RATE_WALK_LOG'


def _log_walks() -> None:
    """Wrap ``generate.run_walk`` (under its own name, so that the pool pickles it by reference) to append
    each finished walk's length and seconds to the file named by ``GENERATION_RATE_WALK_LOG``."""
    import lander_guidance.data.generate as generate

    original = generate.run_walk
    if getattr(original, 'logs_walks', False):
        return

    def run_walk(**kwargs):
        result = original(**kwargs)
        log = os.environ.get(_LOG_ENV)
        if log:
            with open(log, 'a') as f:
                f.write(json.dumps({'walk': result['walk'], 'length': result['length'],
                                    'rejected': result['rejected'], 'seconds': result['seconds']}) + '\n')
        return result

    run_walk.__module__, run_walk.__qualname__, run_walk.logs_walks = generate.__name__, 'run_walk', True
    generate.run_walk = run_walk


def run(*, problem_name: str, trajectories: int, workers: int, seed: int, cold_workers: bool) -> dict:
    from lander_guidance.data.generate import generate_dataset
    from lander_guidance.data.store import read_attrs, read_split

    warm_up_s = None if cold_workers else warm_up(problem_name, seed)
    _log_walks()
    with tempfile.TemporaryDirectory(prefix='generation_rate_') as tmp:
        out = Path(tmp) / f'{problem_name}.h5'
        log = Path(tmp) / 'walks.jsonl'
        log.touch()
        os.environ[_LOG_ENV] = str(log)
        try:
            started = time.perf_counter()
            path = generate_dataset(problem=problem_name, trajectories=trajectories, validation_trajectories=0,
                                    out=out, workers=workers, seed=seed, progress=False)
            seconds = time.perf_counter() - started
        finally:
            del os.environ[_LOG_ENV]
        attrs = read_attrs(path)
        stored = read_split(path, 'train').n_trajectories
        walks_run = [json.loads(line) for line in log.read_text().splitlines()]
    stats = attrs['generator']['walk_stats']['train']
    rate = stored / seconds
    computed = sum(w['length'] for w in walks_run)
    walk_seconds = sum(w['seconds'] for w in walks_run)
    # computed trajectories per second of wall time: what a long run approaches (none of its walks wasted)
    computed_rate = computed / seconds if computed else None
    return {
        'problem': problem_name, 'trajectories': stored, 'workers': workers, 'seed': seed,
        'start_method': multiprocessing.get_start_method(),
        'workers_inherit_compiled_kernels': not cold_workers, 'warm_up_s': warm_up_s,
        'seconds': seconds, 'trajectories_per_s': rate, 'seconds_per_trajectory_per_worker': seconds * workers / stored,
        'walks': int(stats['walks']), 'rejected_solves': int(stats['rejected_solves']),
        'generator_elapsed_s': float(attrs['generator']['elapsed_s_this_run']),
        f'extrapolated_s_for_{TARGET_TRAJECTORIES}': TARGET_TRAJECTORIES / rate,
        'walks_run': len(walks_run), 'trajectories_computed': computed,
        'rejected_solves_computed': sum(w['rejected'] for w in walks_run),
        'walk_seconds_per_computed_trajectory': walk_seconds / computed if computed else None,
        'computed_trajectories_per_s': computed_rate,
        f'extrapolated_s_for_{TARGET_TRAJECTORIES}_at_computed_rate':
            TARGET_TRAJECTORIES / computed_rate if computed_rate else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--problem', default='quad-qc')
    parser.add_argument('--trajectories', type=int, default=200)
    parser.add_argument('--workers', type=int, default=1)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--cold-workers', action='store_true',
                        help='do not compile in this process first: every worker compiles its own kernels')
    args = parser.parse_args()
    result = run(problem_name=args.problem, trajectories=args.trajectories, workers=args.workers,
                 seed=args.seed, cold_workers=args.cold_workers)
    hours = result[f'extrapolated_s_for_{TARGET_TRAJECTORIES}'] / 3600
    warm = '' if result['warm_up_s'] is None else f" (after a {result['warm_up_s']:.1f} s warm-up, not counted)"
    print(f"{result['problem']}: {result['trajectories']} trajectories in {result['seconds']:.1f} s with "
          f"{result['workers']} worker(s){warm}: {result['trajectories_per_s']:.1f} trajectories/s, "
          f"{result['walks']} walks, {result['rejected_solves']} rejected solves; "
          f"{TARGET_TRAJECTORIES:,} trajectories at this rate: {hours:.2f} h")
    if result['computed_trajectories_per_s']:
        long_hours = result[f'extrapolated_s_for_{TARGET_TRAJECTORIES}_at_computed_rate'] / 3600
        print(f"  computed: {result['trajectories_computed']} trajectories in {result['walks_run']} walks "
              f"({result['rejected_solves_computed']} rejected solves), "
              f"{result['walk_seconds_per_computed_trajectory'] * 1e3:.1f} ms each in a worker; "
              f"{result['computed_trajectories_per_s']:.1f} computed trajectories/s -> "
              f"{TARGET_TRAJECTORIES:,} trajectories: {long_hours:.2f} h")
    print(json.dumps(result))


if __name__ == '__main__':
    main()
