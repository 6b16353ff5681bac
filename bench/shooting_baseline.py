"""The generator's solve against a plain baseline of the same multiple shooting, side by side in one run.

Baseline: the same unknowns and residuals (t_f, λ0, nodes; continuity, final state, H(t_f) = 0), each segment
integrated by scipy ``solve_ivp`` (DOP853, rtol = atol = 1e-10) with the model's plain-Python right-hand side,
solved by ``scipy.optimize.root`` (MINPACK hybrid method, finite-difference Jacobian). Both are warm-started
along the same random walk from the same previous solution, as in dataset generation, and both results must
pass the same acceptance criteria.

    .venv/bin/python bench/shooting_baseline.py [--steps 5] [--seed 3]
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import root


def baseline_residual(z: np.ndarray, *, problem, x0: np.ndarray, segments: int) -> np.ndarray:
    model, alpha = problem.model, problem.alpha
    n = model.n_state
    final_time = z[0]
    nodes = np.vstack([np.concatenate((x0, z[1:1 + n])), z[1 + n:].reshape(segments - 1, 2 * n)])

    def rhs(_t, y):
        out = np.empty_like(y)
        model.augmented_rhs(y, alpha, out)
        return out

    h = final_time / segments
    ends = np.array([solve_ivp(rhs, (0.0, h), node, method='DOP853', rtol=1e-10, atol=1e-10).y[:, -1]
                     for node in nodes])
    u = np.empty(model.n_control)
    model.optimal_control(ends[-1], alpha, u)
    return np.concatenate(((ends[:-1] - nodes[1:]).ravel(), ends[-1, :n] - np.asarray(model.target),
                           [model.hamiltonian(ends[-1], u, alpha)]))


def run(*, problem_name: str, steps: int, seed: int) -> dict:
    from lander_guidance.optimal.solve import IndirectSolver
    from lander_guidance.problems import get_problem

    problem = get_problem(problem_name)
    solver = IndirectSolver(problem=problem)
    shooting = solver.shooting
    lower, upper = np.array(problem.model.initial_area_lower), np.array(problem.model.initial_area_upper)
    rng = np.random.default_rng(seed)
    previous = solver.solve(initial_state=rng.uniform(lower, upper))
    ours, baseline, accepted_ours, accepted_baseline = [], [], 0, 0
    for _ in range(steps):
        x0 = np.clip(previous.initial_state + rng.uniform(-0.02, 0.02) * (upper - lower), lower, upper)
        guess = solver.warm_guess(previous, x0)
        started = time.perf_counter()
        solution = solver.solve(initial_state=x0, previous=previous)
        ours.append(time.perf_counter() - started)
        accepted_ours += solver.criteria.rejects(solution) is None

        started = time.perf_counter()
        result = root(lambda z: baseline_residual(z, problem=problem, x0=x0, segments=shooting.config.segments),
                      shooting.pack(guess), method='hybr', options={'xtol': 1e-12})
        baseline.append(time.perf_counter() - started)
        # verified as ours are: the baseline's unknowns, re-solved by our Newton, must already be converged
        final_time, nodes = shooting.unpack(result.x, x0)
        check = shooting.solve(initial_state=x0, guess=type(guess)(final_time=final_time, nodes=nodes))
        accepted_baseline += bool(result.success) and solver.criteria.rejects(check) is None \
            and check.jacobian_evaluations == 1 and check.iterations <= 2
        previous = solution
    return {
        'problem': problem_name, 'steps': steps,
        'ours_median_s': float(np.median(ours)), 'baseline_median_s': float(np.median(baseline)),
        'speedup': float(np.median(baseline) / np.median(ours)),
        'accepted_ours': accepted_ours, 'accepted_baseline': accepted_baseline,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--problem', default='quad-qc')
    parser.add_argument('--steps', type=int, default=5)
    parser.add_argument('--seed', type=int, default=3)
    args = parser.parse_args()
    result = run(problem_name=args.problem, steps=args.steps, seed=args.seed)
    print(f"warm-started walk step, median: ours {result['ours_median_s'] * 1e3:.1f} ms, "
          f"baseline {result['baseline_median_s']:.2f} s -> {result['speedup']:.0f} x")
    print(json.dumps(result))


if __name__ == '__main__':
    main()
