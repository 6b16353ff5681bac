"""Integration grids of the multiple shooting side by side: accuracy and cost of a residual evaluation.

Solves ``--states`` initial states uniform in A with the problem's own grid, then solves each again, warm,
with every grid given as ``--grids`` (integrator:steps per segment) and prints, per grid: the rejected
solves, the largest |H| along the accepted extremals, the largest final-state error and |H| of an
independent DOP853 re-integration (``optimal/verify.py``), and the mean time of one residual evaluation
at the first extremal, with its ratio to the first grid's (measured in this one process).

    .venv/bin/python bench/shooting_grids.py [--problem quad-qc] [--states 20] [--grids rk4:150 rk8:20]
"""
from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

import numpy as np


def residual_seconds(solver, solution, *, repeat: int) -> float:
    """Mean time [s] of ``repeat`` residual evaluations at ``solution``'s unknowns."""
    from lander_guidance.optimal.shooting import ShootingGuess

    shooting = solver.shooting
    z = shooting.pack(ShootingGuess(final_time=shooting.model_time(solution), nodes=solution.nodes))
    x0 = shooting.model.to_model_units(solution.initial_state)
    shooting.residual(z, x0)  # compiled before timing
    started = time.perf_counter()
    for _ in range(repeat):
        shooting.residual(z, x0)
    return (time.perf_counter() - started) / repeat


def run(*, problem_name: str, states: int, grids: list[tuple[str, int]], seed: int, repeat: int = 200) -> list[dict]:
    from lander_guidance.optimal.solve import IndirectSolver
    from lander_guidance.optimal.verify import reference_check
    from lander_sim.problems import get_problem

    problem = get_problem(problem_name)
    model = problem.model
    rng = np.random.default_rng(seed)
    base = IndirectSolver(problem=problem)
    starts = [base.solve(initial_state=x)
              for x in rng.uniform(model.initial_area_lower, model.initial_area_upper, size=(states, model.n_state))]
    starts = [s for s in starts if base.criteria.rejects(s) is None]
    if not starts:
        raise RuntimeError(f'{problem_name}: none of {states} states solved')
    rows = []
    for integrator, steps in grids:
        variant = replace(problem, shooting_integrator=integrator, shooting_steps_per_segment=steps)
        solver = IndirectSolver(problem=variant)
        solutions = [solver.solve(initial_state=s.initial_state, previous=s) for s in starts]
        accepted = [s for s in solutions if solver.criteria.rejects(s) is None]
        checks = [reference_check(problem=variant, solution=s) for s in accepted]
        rows.append({
            'grid': f'{integrator}:{steps}', 'solved': len(starts), 'rejected': len(solutions) - len(accepted),
            'max_abs_hamiltonian': max((s.max_abs_hamiltonian for s in accepted), default=None),
            'reference_max_final_state_error': max((c.final_state_error for c in checks), default=None),
            'reference_max_abs_hamiltonian': max((c.max_abs_hamiltonian for c in checks), default=None),
            'residual_ms': 1e3 * residual_seconds(solver, accepted[0] if accepted else starts[0], repeat=repeat),
        })
    for row in rows:
        row['residual_over_first'] = row['residual_ms'] / rows[0]['residual_ms']
    return rows


def _grid(text: str) -> tuple[str, int]:
    integrator, _, steps = text.partition(':')
    return integrator, int(steps)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--problem', default='quad-qc')
    parser.add_argument('--states', type=int, default=20)
    parser.add_argument('--grids', nargs='+', type=_grid, default=[('rk4', 150), ('rk8', 20)])
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args()
    rows = run(problem_name=args.problem, states=args.states, grids=args.grids, seed=args.seed)
    for row in rows:
        print(f"{row['grid']:>8}: {row['rejected']}/{row['solved']} rejected, max |H| {row['max_abs_hamiltonian']:.2g}, "
              f"DOP853 final error {row['reference_max_final_state_error']:.2g}, |H| "
              f"{row['reference_max_abs_hamiltonian']:.2g}; residual {row['residual_ms']:.3f} ms "
              f"({row['residual_over_first']:.2f} x the first grid's)")
    print(json.dumps(rows))


if __name__ == '__main__':
    main()
