"""Quality of the indirect solutions on random initial states in A, beside an independent direct method.

    .venv/bin/python bench/solver_quality.py [--problem quad-qc] [--n 100] [--direct 5] [--seed 2018]
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np


def run(*, problem_name: str, n: int, direct_count: int, seed: int) -> dict:
    from lander_guidance.optimal.direct import solve_direct
    from lander_guidance.optimal.solve import IndirectSolver
    from lander_guidance.optimal.verify import reference_check
    from lander_guidance.problems import get_problem

    problem = get_problem(problem_name)
    solver = IndirectSolver(problem=problem)
    rng = np.random.default_rng(seed)
    states = rng.uniform(problem.model.initial_area_lower, problem.model.initial_area_upper,
                         size=(n, problem.model.n_state))
    started = time.perf_counter()
    solutions = [solver.solve(initial_state=x0) for x0 in states]
    elapsed = time.perf_counter() - started
    accepted = [s for s in solutions if solver.criteria.rejects(s) is None]
    checks = [reference_check(problem=problem, solution=s) for s in accepted[:10]]
    gaps = []
    for solution in accepted[:direct_count]:
        direct = solve_direct(problem=problem, initial_state=solution.initial_state, intervals=150)
        gaps.append((solution.cost - direct.cost) / direct.cost)
    return {
        'problem': problem_name, 'n': n, 'accepted': len(accepted), 'seconds_per_cold_solve': elapsed / n,
        'max_final_state_error': max(s.final_state_error for s in accepted),
        'max_state_defect': max(s.max_state_defect for s in accepted),
        'max_abs_hamiltonian_51_points': max(s.max_abs_hamiltonian for s in accepted),
        'reference_max_final_state_error': max(c.final_state_error for c in checks),
        'reference_max_abs_hamiltonian': max(c.max_abs_hamiltonian for c in checks),
        'direct_relative_cost_gaps': gaps,
        'final_time_range_s': [min(s.final_time for s in accepted), max(s.final_time for s in accepted)],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--problem', default='quad-qc')
    parser.add_argument('--n', type=int, default=100)
    parser.add_argument('--direct', type=int, default=5)
    parser.add_argument('--seed', type=int, default=2018)
    args = parser.parse_args()
    print(json.dumps(run(problem_name=args.problem, n=args.n, direct_count=args.direct, seed=args.seed), indent=1))


if __name__ == '__main__':
    main()
