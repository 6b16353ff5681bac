"""QUAD-TOC walk steps, the warm step over arcs before and after ``IndirectSolver.warm_time_optimal``, side by side.

The same walks of ``lander generate --problem quad-toc`` (the train split's random streams of ``--seed``, cut at
``--length`` trajectories) are run twice in this one process, walk by walk, by two solvers: ``warm_neighbours``
False (the Levenberg-Marquardt start over the neighbour's structure and its variants, the code before) and True
(Newton alone, from the neighbour's Jacobian where the structure is its own, over the structure and those one short
arc away, then the former as a fallback). The kernels are compiled first, so neither side pays for them. Printed:
CPU seconds per trajectory (all solves, and the warm steps alone), the ratio, the paths the steps took (warm, or a
cold fallback: 'arcs', ...), rejected solves, and the largest |Δt_f| between the two on the states both solved
(the walks draw the same states as long as both accept every step).

    .venv/bin/python bench/warm_time_optimal.py [--walks 2] [--length 25] [--seed 2018] [--json]
"""
from __future__ import annotations

import argparse
import json
import time
from collections import Counter

import numpy as np


def _timed(solver, log: list) -> None:
    """Wrap ``solver.solve`` to log (warm or cold, path, CPU seconds, solution) of every call."""
    original = solver.solve

    def solve(**kwargs):
        started = time.process_time()
        solution = original(**kwargs)
        log.append((kwargs.get('previous') is not None, solver.last_path, time.process_time() - started, solution))
        return solution

    solver.solve = solve


def run(*, walks: int, length: int, seed: int) -> dict:
    from threadpoolctl import threadpool_limits

    from lander_guidance.data.walks import WalkSettings, random_walk
    from lander_guidance.optimal.solve import IndirectSolver
    from lander_sim.problems import get_problem

    problem = get_problem('quad-toc')
    settings = WalkSettings(max_length=length, rescue=problem.walk_rescue)
    sides = {'before': False, 'after': True}
    solvers = {name: IndirectSolver(problem=problem, warm_neighbours=flag) for name, flag in sides.items()}
    logs: dict[str, list] = {name: [] for name in sides}
    out = {name: {'trajectories': 0, 'rejected': 0} for name in sides}
    with threadpool_limits(limits=1):
        solvers['after'].solve(initial_state=np.asarray(problem.demo_initial_state))  # compile the kernels
        for name in sides:
            _timed(solvers[name], logs[name])
        for walk in range(walks):
            for name in sides:
                rng = np.random.default_rng(np.random.SeedSequence((seed, 0, walk)))  # the train split's walk
                result = random_walk(solver=solvers[name], rng=rng, settings=settings)
                out[name]['trajectories'] += len(result.trajectories)
                out[name]['rejected'] += result.rejected
    for name in sides:
        log = logs[name]
        warm = [entry for entry in log if entry[0]]
        out[name].update(
            cpu_s=sum(entry[2] for entry in log), warm_cpu_s=sum(entry[2] for entry in warm), warm_steps=len(warm),
            paths=dict(Counter(entry[1] for entry in warm)))
        out[name]['s_per_trajectory'] = out[name]['cpu_s'] / max(1, out[name]['trajectories'])
        out[name]['s_per_warm_step'] = out[name]['warm_cpu_s'] / max(1, len(warm))
    before = {tuple(np.round(s[3].initial_state, 12)): s[3] for s in logs['before']}
    gaps = [abs(s[3].final_time - before[key].final_time) for s in logs['after']
            if (key := tuple(np.round(s[3].initial_state, 12))) in before
            and solvers['after'].criteria.rejects(s[3]) is None
            and solvers['before'].criteria.rejects(before[key]) is None]
    out['common_states'] = len(gaps)
    out['max_abs_final_time_difference_s'] = float(max(gaps, default=float('nan')))
    out['ratio_s_per_trajectory'] = out['before']['s_per_trajectory'] / out['after']['s_per_trajectory']
    out['ratio_s_per_warm_step'] = out['before']['s_per_warm_step'] / out['after']['s_per_warm_step']
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--walks', type=int, default=2)
    parser.add_argument('--length', type=int, default=25, help='trajectories per walk at most')
    parser.add_argument('--seed', type=int, default=2018)
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args()
    out = run(walks=args.walks, length=args.length, seed=args.seed)
    if args.json:
        print(json.dumps(out))
        return
    for name in ('before', 'after'):
        side = out[name]
        print(f"{name:>6}: {side['trajectories']} trajectories, {side['rejected']} rejected, "
              f"{side['s_per_trajectory']:.3f} CPU s per trajectory, {side['s_per_warm_step']:.3f} per warm step "
              f"({side['warm_steps']}: {side['paths']})")
    print(f"ratio (before / after): {out['ratio_s_per_trajectory']:.2f}x per trajectory, "
          f"{out['ratio_s_per_warm_step']:.2f}x per warm step; max |t_f after - t_f before| "
          f"{out['max_abs_final_time_difference_s']:.2e} s on {out['common_states']} states solved by both")


if __name__ == '__main__':
    main()
