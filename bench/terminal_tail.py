"""The DNN's optimality tail from A, variant by variant on the same states: each landing flown and scored as ``lander
evaluate`` flies and scores it (``closed_loop.fly``, ``metrics.evaluate_landing``), the optimal landing of each state
solved once and kept under ``--cache`` (one pickle per state), so that the variants cost only their flights.

A variant is a JSON object of the dnn law's settings (``baselines.laws.make_policy``), e.g. '{}' (the bare network),
'{"terminal_radius_tu": 3}', '{"terminal_radius_tu": 3, "terminal_reach_s": 15}', '{"terminal_radius_tu": 1,
"terminal_stall_s": 0.03, "terminal_stall_radius_tu": 10, "terminal_decay_per_s": 1.5}'; with "reach_receding": false
the reach tests every state, not only the receding ones (``learning.terminal.TerminalHandoverPolicy``). Printed per
variant: success, optimality error mean/median/max, and the ``--top`` landings by optimality error with, after their
first pass within ``--near`` tolerance units of the target: the entry time [s], the time [s] from the pass to the
entry and the highest altitude [m] in between.

    .venv/bin/python bench/terminal_tail.py --problem tvr-qc --cache data/evalcache/tvr-qc [--n 200] [--seed 0]
        --variant '{}' --variant '{"terminal_radius_tu": 3}' [--top 5] [--records OUT.jsonl] [--indices 3,16]
"""
from __future__ import annotations

import argparse
import json
import os
import pickle
from pathlib import Path

import numpy as np


def optimal_entry(*, solver, initial_state: np.ndarray, path: Path) -> dict:
    """The optimal landing of ``initial_state``: {'optimal', 'accepted', 'dense'}, from ``path`` or solved and kept
    there (written, then renamed)."""
    if path.exists():
        with open(path, 'rb') as f:
            return pickle.load(f)
    optimal = solver.solve(initial_state=initial_state)
    accepted = solver.criteria.rejects(optimal) is None
    entry = {'optimal': optimal, 'accepted': accepted,
             'dense': solver.dense_trajectory(optimal) if accepted else None}
    tmp = path.with_name(path.name + '.tmp')
    with open(tmp, 'wb') as f:
        pickle.dump(entry, f)
    os.replace(tmp, path)
    return entry


def excursion(*, problem, times: np.ndarray, states: np.ndarray, near_tu: float) -> dict:
    """After the flight's first pass within ``near_tu`` of the target and before its first entry into the success
    region (its end when it never enters): the highest altitude [m], the time [s] spent, the closest approach
    [tolerance units] and the state at the pass (SI); and the entry time [s] (None when it never enters)."""
    distances = problem.tolerance_units_distance(states)
    inside = [k for k, x in enumerate(states) if problem.in_success_region(x)]
    end = inside[0] if inside else len(states) - 1
    near = np.flatnonzero(distances[:end + 1] <= near_tu)
    entry_time = float(times[end]) if inside else None
    if near.size == 0:
        return {'near_time_s': None, 'entry_time_s': entry_time}
    first = int(near[0])
    z = states[first:end + 1, problem.model.altitude_index]
    closest = first + int(np.argmin(distances[first:end + 1]))
    return {'near_time_s': float(times[first]), 'entry_time_s': entry_time,
            'after_near_s': float(times[end] - times[first]),
            'max_altitude_after_near_m': float(np.max(z)),
            'state_at_near': [float(v) for v in states[first]],
            'closest_tu': float(distances[closest])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--problem', default='tvr-qc')
    parser.add_argument('--model', default=None, help='default: the shipped model')
    parser.add_argument('--cache', required=True, type=Path)
    parser.add_argument('--n', type=int, default=200)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--indices', default='', help='comma-separated: only these landings of the draw')
    parser.add_argument('--variant', action='append', default=[], help="JSON of the dnn law's settings")
    parser.add_argument('--near', type=float, default=10.0, help='[tolerance units] the first pass near the target')
    parser.add_argument('--top', type=int, default=5)
    parser.add_argument('--records', default=None, help='every landing of every variant as JSON lines')
    args = parser.parse_args()

    from threadpoolctl import threadpool_limits

    from lander_guidance.baselines.laws import make_policy
    from lander_guidance.evaluation.closed_loop import LoopSettings, fly
    from lander_guidance.evaluation.metrics import evaluate_landing
    from lander_guidance.evaluation.offline import draw_initial_states, summarise
    from lander_guidance.learning.policy import default_model_dir, load_policy
    from lander_guidance.optimal.solve import IndirectSolver
    from lander_sim.problems import get_problem

    problem = get_problem(args.problem)
    network = load_policy(args.model or default_model_dir(args.problem))
    settings = LoopSettings(limits=problem.extended_limits(0))  # as `lander evaluate` from A
    solver = IndirectSolver(problem=problem)
    states = draw_initial_states(problem_name=args.problem, n=args.n, seed=args.seed)
    indices = [int(v) for v in args.indices.split(',')] if args.indices else list(range(args.n))
    args.cache.mkdir(parents=True, exist_ok=True)
    variants = [json.loads(v) for v in (args.variant or ['{}'])]
    out = open(args.records, 'w') if args.records else None
    with threadpool_limits(limits=1):
        for variant in variants:
            records = []
            for i in indices:
                x0 = states[i]
                entry = optimal_entry(solver=solver, initial_state=x0,
                                      path=args.cache / f'seed{args.seed}_{i:05d}.pkl')
                options = dict(variant)
                receding = options.pop('reach_receding', True)
                policy = make_policy(law='dnn', problem=problem, dnn=network, optimal=None,
                                     control_rate_hz=settings.control_rate_hz, **options)
                if hasattr(policy, 'reach_receding'):
                    policy.reach_receding = bool(receding)
                run = fly(problem=problem, policy=policy, initial_state=x0, settings=settings)
                evaluation = evaluate_landing(problem=problem, times=run.times, states=run.states,
                                              controls=run.controls,
                                              optimal=entry['optimal'] if entry['accepted'] else None,
                                              optimal_dense=entry['dense'])
                record = evaluation.as_dict()
                record.update(index=i, variant=variant, end_reason=run.end_reason, flight_time=float(run.times[-1]),
                              optimal_solved=bool(entry['accepted']), initial_state=[float(v) for v in x0],
                              **excursion(problem=problem, times=run.times, states=run.states, near_tu=args.near))
                records.append(record)
                if out:
                    out.write(json.dumps(record) + '\n')
                    out.flush()
            summary = summarise(records)
            print(json.dumps({'variant': variant, **{k: summary[k] for k in (
                'n', 'success_rate', 'optimality_error', 'optimality_error_median', 'optimality_error_max',
                'optimal_unsolved')}}), flush=True)
            scored = sorted((r for r in records if r['optimality_error'] is not None),
                            key=lambda r: -r['optimality_error'])
            for r in scored[:args.top]:
                print(f'  #{r["index"]:<4} error {r["optimality_error"]:+8.2%}  success {r["success"]!s:5}  '
                      f'entry {r.get("entry_time_s") or 0:6.1f} s  after near {r.get("after_near_s") or 0:6.1f} s  '
                      f'max z after near {r.get("max_altitude_after_near_m") or 0:7.1f} m', flush=True)
            for r in records:
                if not r['success']:
                    print(f'  #{r["index"]:<4} failed: {r["end_reason"]}, '
                          f'closest {r["distance_tolerance_units"]:.2f} tu')
    if out:
        out.close()


if __name__ == '__main__':
    main()
