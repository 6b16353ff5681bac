"""What the arc-structure shooting buys on arbitrary starts: the same states solved with and without it.

The initial states are ``lander evaluate``'s (uniform in A, its seed), each solved by the indirect solver
as an evaluation solves it (warm start none, then cold, the continuation in α and, where enabled, the arc
structures read off a direct solution). Printed, for each setting, side by side in one run: the states
accepted, the seconds in all, and the ratio of the two. The kernels are compiled first (one cold solve with
each setting, not counted).

    .venv/bin/python bench/arc_structures.py [--problem tvr-moc] [--n 12] [--seed 0]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from lander_guidance.evaluation.offline import draw_initial_states
from lander_guidance.optimal.singular import ArcShooting
from lander_guidance.optimal.solve import IndirectSolver
from lander_sim.problems import get_problem


def compare(*, problem_name: str, n: int, seed: int) -> dict:
    problem = get_problem(problem_name)
    states = draw_initial_states(problem_name=problem_name, n=n, seed=seed)
    solvers = {'without arcs': IndirectSolver(problem=problem, arc_structures=False),
               'with arcs': IndirectSolver(problem=problem, arc_structures=True)}
    for solver in solvers.values():  # compile the kernels
        solver.solve(initial_state=problem.default_initial_state)
    shooting = ArcShooting(problem=problem)  # and the arc propagator, which that solve need not reach
    shooting.residual(np.zeros(problem.model.n_state + 3) + 0.1, np.ones(problem.model.n_state), [1, 1, 1])
    results = {}
    for label, solver in solvers.items():
        started = time.perf_counter()
        accepted, paths = 0, {}
        for x0 in states:
            solution = solver.solve(initial_state=x0)
            if solver.criteria.rejects(solution) is None:
                accepted += 1
                paths[solver.last_path] = paths.get(solver.last_path, 0) + 1
        results[label] = {'accepted': accepted, 'seconds': time.perf_counter() - started, 'paths': paths}
        print(f'{label:>13}: {accepted}/{n} accepted in {results[label]["seconds"]:.1f} s (by path: {paths})',
              flush=True)
    ratio = results['with arcs']['seconds'] / results['without arcs']['seconds']
    print(f'time with arcs / without: {ratio:.1f}x')
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--problem', default='tvr-moc')
    parser.add_argument('--n', type=int, default=12)
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args()
    compare(problem_name=args.problem, n=args.n, seed=args.seed)


if __name__ == '__main__':
    main()
