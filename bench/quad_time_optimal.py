"""QUAD-TOC (α = 1) over arc structures on states drawn uniformly from A: solved share, paths, time per solve, the
t_f gap to an independent direct time-optimal solution, and why the states that fail fail.

``lander verify --states uniform`` draws the same states (``attempt_solves``: one uniform draw of all states from
``default_rng(seed)``); this adds, per state, the solver's path, its message, the structure and the solve time.
One process; the kernels are compiled by a solve of the demo state first (not counted).

    .venv/bin/python bench/quad_time_optimal.py [--n 60] [--seed 2018] [--direct 60]
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from lander_guidance.optimal.quality import direct_agreement
from lander_guidance.optimal.solve import IndirectSolver
from lander_sim.problems import get_problem


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--n', type=int, default=60)
    parser.add_argument('--seed', type=int, default=2018)
    parser.add_argument('--direct', type=int, default=60, help='accepted states compared with direct collocation')
    args = parser.parse_args()
    problem = get_problem('quad-toc')
    model = problem.model
    solver = IndirectSolver(problem=problem)
    solver.solve(initial_state=problem.default_initial_state)  # compiles the kernels
    states = np.random.default_rng(args.seed).uniform(model.initial_area_lower, model.initial_area_upper,
                                                      size=(args.n, model.n_state))
    rows, accepted = [], []
    for x0 in states:
        started = time.perf_counter()
        solution = solver.solve(initial_state=x0)
        seconds = time.perf_counter() - started
        ok = solver.criteria.rejects(solution) is None
        rows.append({'x0': [round(float(v), 4) for v in x0], 'accepted': ok, 'path': solver.last_path,
                     'seconds': round(seconds, 2), 'tf': solution.final_time,
                     'singular_arc': bool(solution.arcs and any(a.mode.startswith('singular') for a in solution.arcs)),
                     'structure': '-'.join(a.mode for a in solution.arcs) if solution.arcs else None,
                     'message': solution.message})
        if ok:
            accepted.append(solution)
    agreement = direct_agreement(problem=problem, solutions=accepted[:args.direct])
    seconds = [row['seconds'] for row in rows]
    report = {
        'problem': problem.name, 'alpha': problem.alpha, 'seed': args.seed, 'attempts': args.n,
        'accepted': len(accepted), 'with_singular_arc': sum(row['singular_arc'] for row in rows if row['accepted']),
        'paths': {path: sum(row['path'] == path for row in rows) for path in sorted({row['path'] for row in rows})},
        'seconds_per_solve': {'mean': float(np.mean(seconds)), 'median': float(np.median(seconds)),
                              'max': float(np.max(seconds))},
        'direct_compared': len(agreement.gaps), 'direct_failures': agreement.direct_failures,
        'direct_max_abs_gap': agreement.max_abs_gap,
        'direct_gap_range': [min(agreement.gaps), max(agreement.gaps)] if agreement.gaps else None,
        'direct_cold_local_optima': agreement.guided_better,
        'failed': [row for row in rows if not row['accepted']],
        'structures': sorted({row['structure'] for row in rows if row['accepted'] and row['structure']}),
    }
    print(json.dumps(report, indent=1))


if __name__ == '__main__':
    main()
