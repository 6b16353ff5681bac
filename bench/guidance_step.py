"""Guidance step (both networks on one state, numpy) against one optimal solve from the same state.

Prints the median times and their ratio, measured side by side in one run:
    .venv/bin/python bench/guidance_step.py [--problem quad-qc] [--model DIR]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def median_time(function, *, repeat: int, number: int) -> float:
    """Median over ``repeat`` rounds of the mean time of ``number`` calls [s]."""
    rounds = []
    for _ in range(repeat):
        started = time.perf_counter()
        for _ in range(number):
            function()
        rounds.append((time.perf_counter() - started) / number)
    return float(np.median(rounds))


def run(*, problem_name: str, model_dir: Path | None, seed: int) -> dict:
    from lander_guidance.learning.policy import default_model_dir, load_policy
    from lander_guidance.optimal.solve import IndirectSolver
    from lander_sim.problems import get_problem

    problem = get_problem(problem_name)
    policy = load_policy(model_dir or default_model_dir(problem_name))
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(problem.model.initial_area_lower, problem.model.initial_area_upper)
    solver = IndirectSolver(problem=problem)
    solution = solver.solve(initial_state=x0)  # compiles the kernels, builds the transcription
    neighbour = solver.solve(initial_state=x0 + 1e-3)
    policy(x0)
    step = median_time(lambda: policy(x0), repeat=21, number=2000)
    cold = median_time(lambda: solver.solve(initial_state=x0), repeat=7, number=1)
    warm = median_time(lambda: solver.solve(initial_state=x0, previous=neighbour), repeat=7, number=1)
    return {
        'problem': problem_name, 'initial_state': x0.tolist(), 'solution_converged': solution.converged,
        'guidance_step_us': step * 1e6, 'cold_solve_ms': cold * 1e3, 'warm_solve_ms': warm * 1e3,
        'cold_solve_over_step': cold / step, 'warm_solve_over_step': warm / step,
    }


def step_arguments(description: str) -> argparse.Namespace:
    """--problem, --model and --seed of the guidance-step benches."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument('--problem', default='quad-qc')
    parser.add_argument('--model', type=Path, default=None)
    parser.add_argument('--seed', type=int, default=0)
    return parser.parse_args()


def main() -> None:
    args = step_arguments(__doc__.splitlines()[0])
    result = run(problem_name=args.problem, model_dir=args.model, seed=args.seed)
    print(f"guidance step (numpy, 2 networks, 1 state): {result['guidance_step_us']:.2f} us median")
    print(f"optimal solve, cold (direct guess + shooting): {result['cold_solve_ms']:.1f} ms  "
          f"-> {result['cold_solve_over_step']:.3g} x the guidance step")
    print(f"optimal solve, warm-started shooting:          {result['warm_solve_ms']:.1f} ms  "
          f"-> {result['warm_solve_over_step']:.3g} x the guidance step")
    print(json.dumps(result))


if __name__ == '__main__':
    main()
