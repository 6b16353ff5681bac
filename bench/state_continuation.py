"""The continuation in the initial state on arbitrary TVR-MOC starts: how many it solves, and at what cost.

The initial states are ``lander evaluate``'s (uniform in A, its seed). Each is solved by
the solver's continuation in the initial state alone (``IndirectSolver.solve_by_state_continuation``): from the
vertical descent with its altitude, speed and mass (solved cold), then, where that path stops, from the nearest
of the extremals it found for the states before (``--neighbours``), each path within the time budget; and, side
by side, by the cold start alone (direct transcription, then
the bang-bang multiple shooting). Printed per state: accepted or not, wall seconds, steps, shots and the final
arc structure; then the totals and the ratio of the mean times.

    .venv/bin/python bench/state_continuation.py [--problem tvr-moc] [--n 12] [--seed 0] [--budget 240]
        [--neighbours 1]
"""
from __future__ import annotations

import argparse
import time

from lander_guidance.evaluation.offline import draw_initial_states
from lander_guidance.optimal.solve import IndirectSolver
from lander_guidance.optimal.state_continuation import StateContinuationSettings
from lander_sim.problems import get_problem


def compare(*, problem_name: str, n: int, seed: int, budget_s: float, neighbours: int) -> dict:
    problem = get_problem(problem_name)
    states = draw_initial_states(problem_name=problem_name, n=n, seed=seed)
    solver = IndirectSolver(problem=problem)
    solver.solve(initial_state=problem.default_initial_state, homotopy=False)  # compile the kernels
    solver.state_continuation_settings = StateContinuationSettings(time_budget_s=budget_s, neighbours=neighbours)
    totals = {'cold': [0, 0.0], 'continuation': [0, 0.0]}
    for k, x0 in enumerate(states):
        started = time.perf_counter()
        cold = solver.solve(initial_state=x0, homotopy=False)
        cold_ok = solver.criteria.rejects(cold) is None
        cold_s = time.perf_counter() - started
        started = time.perf_counter()
        solution = solver.solve_by_state_continuation(x0)
        seconds = time.perf_counter() - started
        result, via = solver.last_state_continuation
        accepted = solution is not None
        for label, ok, seconds in (('cold', cold_ok, cold_s), ('continuation', accepted, seconds)):
            totals[label][0] += int(ok)
            totals[label][1] += seconds
        structure = '-'.join(result.structures[-1][1]) if result.structures else '-'
        print(f'state {k:3d}: cold {"yes" if cold_ok else "no ":3s} {cold_s:6.1f} s | continuation '
              f'{"yes" if accepted else "no ":3s} {seconds:6.1f} s, s = {result.reached:.4f}, '
              f'{result.steps} steps, {result.shots} shots, {structure}'
              + (f' (from the {via})' if accepted else f' ({result.message})'), flush=True)
    for label, (count, seconds) in totals.items():
        print(f'{label:>12}: {count}/{n} accepted, {seconds:.1f} s in all')
    print(f'mean time continuation / cold: {totals["continuation"][1] / max(totals["cold"][1], 1e-9):.1f}x')
    return totals


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--problem', default='tvr-moc')
    parser.add_argument('--n', type=int, default=12)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--budget', type=float, default=240.0, help='wall seconds per path')
    parser.add_argument('--neighbours', type=int, default=1,
                        help='stored extremals to continue from when the path from the walk start stops')
    args = parser.parse_args()
    compare(problem_name=args.problem, n=args.n, seed=args.seed, budget_s=args.budget, neighbours=args.neighbours)


if __name__ == '__main__':
    main()
