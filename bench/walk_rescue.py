"""What the retries of a failed warm walk step buy: the same walks under each retry rule, side by side.

For each problem, the same walks (same seeds, ``lander generate``'s random streams) run in worker
processes once under each ``WalkSettings.rescue``: a failed warm step retried cold then by continuation in α,
cold only, or not at all (the walk ends at its first failed warm step and the next walk starts). Printed
per problem and setting: the failed warm steps the retry solved, the rejected ones, the seconds the
retries took, and the trajectories per second with its ratio to the first setting's. The kernels are compiled in this
process first (one cold solve per problem, not counted).

    .venv/bin/python bench/walk_rescue.py [--problems quad-qc,tvr-moc] [--walks 8] [--workers 2]
"""
from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor

from lander_guidance.data.walks import RESCUES
from lander_sim.problems import PROBLEMS

SEED = 2018
SPLIT_ID = 0  # the train split's streams


def _walk(problem_name: str, walk: int, rescue: str) -> dict:
    from lander_guidance.data.walks import WalkSettings, random_walk
    from lander_guidance.data.generate import _solver
    import numpy as np
    from threadpoolctl import threadpool_limits

    rng = np.random.default_rng(np.random.SeedSequence((SEED, SPLIT_ID, walk)))
    started = time.perf_counter()
    with threadpool_limits(limits=1):
        result = random_walk(solver=_solver(problem_name), rng=rng, settings=WalkSettings(rescue=rescue))
    return {'trajectories': len(result.trajectories), 'rejected': result.rejected, 'rescued': result.rescued,
            'rescue_seconds': result.rescue_seconds, 'end_reason': result.end_reason,
            'seconds': time.perf_counter() - started}


def _warm_up(problem_name: str) -> None:
    import numpy as np
    from lander_guidance.data.generate import _solver

    solver = _solver(problem_name)
    lower, upper = solver.problem.walk_start_area
    solver.solve(initial_state=np.random.default_rng(SEED).uniform(lower, upper))


def measure(*, problem_name: str, walks: int, workers: int) -> dict:
    _warm_up(problem_name)  # forked workers inherit the compiled kernels
    row = {'problem': problem_name, 'walks': walks}
    for rescue in RESCUES:
        started = time.perf_counter()
        with ProcessPoolExecutor(max_workers=workers) as pool:
            results = list(pool.map(_walk, [problem_name] * walks, range(walks), [rescue] * walks))
        seconds = time.perf_counter() - started
        trajectories = sum(r['trajectories'] for r in results)
        row[rescue] = {'seconds': seconds, 'trajectories': trajectories, 'trajectories_per_s': trajectories / seconds,
                    'rejected': sum(r['rejected'] for r in results),
                    'rescued': sum(r['rescued'] for r in results),
                    'rescue_seconds': sum(r['rescue_seconds'] for r in results),
                    'end_reasons': sorted(r['end_reason'] for r in results)}
    full = row[RESCUES[0]]
    row['warm_failures'] = full['rescued'] + sum(1 for reason in full['end_reasons'] if reason == 'solve rejected')
    for rescue in RESCUES[1:]:
        row[f'rate_ratio_{rescue}_over_{RESCUES[0]}'] = row[rescue]['trajectories_per_s'] / full['trajectories_per_s']
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--problems', default=",".join(PROBLEMS))
    parser.add_argument('--walks', type=int, default=8)
    parser.add_argument('--workers', type=int, default=2)
    args = parser.parse_args()
    for name in args.problems.split(','):
        row = measure(problem_name=name, walks=args.walks, workers=args.workers)
        print(f"{name}: {row['walks']} walks, {row['warm_failures']} failed warm steps with rescue "
              f"{RESCUES[0]}", flush=True)
        for rescue in RESCUES:
            r = row[rescue]
            ratio = row.get(f'rate_ratio_{rescue}_over_{RESCUES[0]}', 1.0)
            print(f"  rescue {rescue}: {r['rescued']} rescued, {r['rejected']} rejected, retries "
                  f"{r['rescue_seconds']:.1f} s; {r['trajectories']} trajectories in {r['seconds']:.1f} s = "
                  f"{r['trajectories_per_s']:.1f}/s, {ratio:.2f}x the rate of {RESCUES[0]}", flush=True)
        print(json.dumps(row), flush=True)


if __name__ == '__main__':
    main()
