"""A lower bound on any terminal law at a handover: for each landing the bare network fails, fly the variant, take
the state where its regulator took the landing over (``TerminalHandoverPolicy.reached_at``: the reach or the stall),
solve the time-optimal landing from it and score handover time + that optimum's time to the run's entry distance
against the reference (the optimum from the start to the same distance), as ``metrics.evaluate_landing`` scores.

    .venv/bin/python bench/terminal_bound.py --problem quad-toc --model imit/models/quad_toc \
        --cache data/evalcache/quad-toc --n 200 --seed 0 \
        --variant '{"terminal_radius_tu": 1, "terminal_stall_s": 0.03, "terminal_stall_radius_tu": 10}'

The failures are those of the bare network on the same states, flown again here; the optimum of each start comes
from ``--cache`` (``bench/terminal_tail.py``'s, solved there when missing). Printed: one JSON line per failure
(error, handover time [s] and distance [tolerance units], bound) and the means.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--problem', default='quad-toc')
    parser.add_argument('--model', default=None, help='default: the shipped model')
    parser.add_argument('--cache', required=True, type=Path)
    parser.add_argument('--n', type=int, default=200)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--variant', required=True, help="JSON of the dnn law's settings, with a reach or a stall")
    args = parser.parse_args()

    from threadpoolctl import threadpool_limits

    from terminal_tail import optimal_entry  # this folder, first on the path when run as a script
    from lander_guidance.baselines.laws import make_policy
    from lander_guidance.evaluation.closed_loop import LoopSettings, fly
    from lander_guidance.evaluation.metrics import evaluate_landing, optimal_cost_to_distance
    from lander_guidance.evaluation.offline import draw_initial_states
    from lander_guidance.learning.policy import default_model_dir, load_policy
    from lander_guidance.optimal.solve import IndirectSolver
    from lander_sim.problems import get_problem

    problem = get_problem(args.problem)
    network = load_policy(args.model or default_model_dir(args.problem))
    settings = LoopSettings(limits=problem.extended_limits(0))
    solver = IndirectSolver(problem=problem)
    states = draw_initial_states(problem_name=args.problem, n=args.n, seed=args.seed)
    options = json.loads(args.variant)
    args.cache.mkdir(parents=True, exist_ok=True)
    records = []
    with threadpool_limits(limits=1):
        for i, x0 in enumerate(states):
            entry = optimal_entry(solver=solver, initial_state=x0, path=args.cache / f'seed{args.seed}_{i:05d}.pkl')
            if not entry['accepted']:
                continue
            scored = {}
            for name, settings_of in (('bare', {}), ('variant', options)):
                policy = make_policy(law='dnn', problem=problem, dnn=network, optimal=None,
                                     control_rate_hz=settings.control_rate_hz, **settings_of)
                run = fly(problem=problem, policy=policy, initial_state=x0, settings=settings)
                scored[name] = (policy, run, evaluate_landing(problem=problem, times=run.times, states=run.states,
                                                              controls=run.controls, optimal=entry['optimal'],
                                                              optimal_dense=entry['dense']))
                if name == 'bare' and scored['bare'][2].success:
                    break
            if 'variant' not in scored:
                continue
            policy, run, evaluation = scored['variant']
            handover = getattr(policy, 'reached_at', None)
            if handover is None or evaluation.optimal_cost is None:
                continue
            k = int(np.flatnonzero(np.all(run.states == handover, axis=1))[0])
            tail = solver.solve(initial_state=handover)
            if solver.criteria.rejects(tail) is not None:
                continue
            times, rows, cost = solver.dense_trajectory(tail)
            tail_s = optimal_cost_to_distance(problem=problem, times=times, states=rows[:, :problem.model.n_state],
                                              cumulative_cost=cost, distance=evaluation.distance_tolerance_units)
            reference = evaluation.optimal_cost
            record = {'index': i, 'error': evaluation.optimality_error, 'handover_s': float(run.times[k]),
                      'handover_tu': float(problem.tolerance_units_distance(handover)), 'optimal_tail_s': tail_s,
                      'bound': (float(run.times[k]) + tail_s - reference) / reference}
            records.append(record)
            print(json.dumps(record), flush=True)
    if records:
        print(json.dumps({'failures_scored': len(records),
                          'error_mean': float(np.mean([r['error'] for r in records])),
                          'error_max': float(np.max([r['error'] for r in records])),
                          'bound_mean': float(np.mean([r['bound'] for r in records])),
                          'bound_min': float(np.min([r['bound'] for r in records])),
                          'bound_max': float(np.max([r['bound'] for r in records]))}))


if __name__ == '__main__':
    main()
