"""What MPC's re-planning rate costs and buys: success, cost excess over the undispersed optimum and compute per
landing at several re-planning periods, undispersed and under the problem's default dispersions (×1).

The initial states are those of ``lander robustness --seed S`` (``draw_initial_states``), landing i with the errors
of ``landing_seed(S, i)``, each law's first plan the undispersed optimum from the true state, as there:
    .venv/bin/python bench/mpc_rates.py [--problem ssc-moc] [--n 8] [--seed 0] [--periods 2.5,5,10] [--json FILE]
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np


def run(*, problem_name: str, n: int, seed: int, periods: list[float]) -> dict:
    from lander_guidance.baselines.mpc import MpcGuidance
    from lander_guidance.evaluation.closed_loop import fly
    from lander_guidance.evaluation.metrics import evaluate_landing
    from lander_guidance.evaluation.offline import draw_initial_states
    from lander_guidance.evaluation.robustness import TimedPolicy
    from lander_sim.dispersions import DispersionSet, default_dispersions, landing_seed
    from lander_sim.problems import get_problem
    from lander_guidance.optimal.solve import IndirectSolver

    problem = get_problem(problem_name)
    solver = IndirectSolver(problem=problem)
    sets = {'none': DispersionSet(name='none'), 'default': default_dispersions(problem)}
    rows = {(period, name): [] for period in periods for name in sets}
    for index, x0 in enumerate(draw_initial_states(problem_name=problem_name, n=n, seed=seed)):
        optimal = solver.solve(initial_state=x0)
        if solver.criteria.rejects(optimal) is not None:
            continue
        dense = solver.dense_trajectory(optimal)
        for period in periods:
            for name, dispersions in sets.items():
                mpc = MpcGuidance(problem=problem, initial_solution=optimal, replan_period_s=period)
                policy = TimedPolicy(mpc)
                run_ = fly(problem=problem, policy=policy, initial_state=x0, dispersions=dispersions,
                           dispersion_seed=landing_seed(seed, index))
                evaluation = evaluate_landing(problem=problem, times=run_.times, states=run_.states,
                                              controls=run_.applied_controls, optimal=optimal, optimal_dense=dense)
                rows[(period, name)].append({
                    'success': evaluation.success, 'excess': evaluation.optimality_error,
                    'guidance_s': float(np.sum(policy.step_times)), 'replans': len(mpc.solve_times_s),
                    'failed': mpc.failed_replans, 'cold': mpc.cold_replans, 'fallback_ticks': mpc.fallback_ticks,
                    'reason': run_.end_reason})
    table = []
    for (period, name), flights in rows.items():
        excess = [f['excess'] for f in flights if f['success'] and f['excess'] is not None]
        table.append({
            'period_s': period, 'dispersions': name, 'n': len(flights),
            'success_rate': sum(f['success'] for f in flights) / len(flights),
            'cost_excess_mean': float(np.mean(excess)) if excess else None,
            'guidance_per_landing_s': float(np.mean([f['guidance_s'] for f in flights])),
            'replans_per_landing': float(np.mean([f['replans'] for f in flights])),
            'failed_replans': sum(f['failed'] for f in flights), 'cold_replans': sum(f['cold'] for f in flights),
            'landings_with_fallback': sum(f['fallback_ticks'] > 0 for f in flights),
            'end_reasons': {r: sum(f['reason'] == r for f in flights) for r in sorted({f['reason'] for f in flights})}})
    return {'problem': problem_name, 'n': n, 'seed': seed, 'periods_s': periods, 'rows': table}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--problem', default='ssc-moc')
    parser.add_argument('--n', type=int, default=8)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--periods', default='2.5,5,10', help='re-planning periods [s], comma-separated')
    parser.add_argument('--json', default=None, help='also write the result here')
    args = parser.parse_args()
    started = time.perf_counter()
    result = run(problem_name=args.problem, n=args.n, seed=args.seed,
                 periods=[float(p) for p in args.periods.split(',')])
    result['wall_s'] = time.perf_counter() - started
    print(f"{result['problem']}, {args.n} states of seed {args.seed} ({result['wall_s']:.0f} s)")
    print('| period [s] | dispersions | success | cost excess | guidance per landing [s] | re-plans | failed | '
          'cold | with ZEM/ZEV |')
    print('|---|---|---|---|---|---|---|---|---|')
    for r in result['rows']:
        excess = '-' if r['cost_excess_mean'] is None else f"{100 * r['cost_excess_mean']:.2f} %"
        print(f"| {r['period_s']:g} | {r['dispersions']} | {100 * r['success_rate']:.0f} % ({r['n']}) | {excess} | "
              f"{r['guidance_per_landing_s']:.3f} | {r['replans_per_landing']:.1f} | {r['failed_replans']} | "
              f"{r['cold_replans']} | {r['landings_with_fallback']} |")
    if args.json:
        with open(args.json, 'w') as out:
            json.dump(result, out, indent=1)


if __name__ == '__main__':
    main()
