"""Why the DNN misses from its walks' start states under dispersions: per landing, where it is at its closest
approach, group by group (|r|/τr, |v|/τv, |θ|/τθ, |ω|/τω), and with which constant errors.

The states and landing seeds are those of ``bench/walk_start_dispersed.py --seed S`` (N uniform in
``Problem.walk_start_area``, landing i with the errors of ``landing_seed(S, i)``), flown through the navigation
filter designed for the default set (×1) under the default set × each of ``--levels``, or one part of it
(``bench/dispersion_parts.py``'s parts: a part alone draws the same constant errors as in the whole set). Only the
filtered law (the bare network lands none of TVR-MOC's), one process.

    .venv/bin/python bench/terminal_misses.py [--problem tvr-moc] [--n 20] [--seed 0] [--levels 1]
        [--indices 0,3,...] [--parts all,noise,...] [--terminal-radius TU] [--terminal-reach S] [--terminal-hold]
        [--no-filter] [--thrust-margin F --margin-rule final-burn] [--estimate-thrust] [--time-limit S] [--reference]
        [--fallback-model NAME --fallback-radius TU --fallback-window S] [--states walk|uniform] [--trace] [--json FILE]

``--states uniform``: the states of ``lander evaluate --seed S`` (uniform in A) instead of the walk starts; the
fallback flags are ``lander robustness``'s (``learning.domain_guard``).

Per landing: success, end reason, closest approach (tu) and its groups, the time spent inside the regulator's
radius, the drawn steering bias [rad] and thrust scale; per part a summary line (success, the mean cost against
the same landing flown undispersed with the same law, over those landing both ways, with ``--reference``).
"""
from __future__ import annotations

import argparse
import json

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--problem', default='tvr-moc')
    parser.add_argument('--n', type=int, default=20)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--levels', default='1', help='comma-separated multiples of the default set')
    parser.add_argument('--indices', default='')
    parser.add_argument('--parts', default='all')
    parser.add_argument('--terminal-radius', type=float, default=0.0)
    parser.add_argument('--terminal-reach', type=float, default=0.0,
                        help='[s] with --terminal-radius: the regulator\'s reach horizon (learning.terminal; 0: off)')
    parser.add_argument('--terminal-hold', action='store_true', help='the regulator\'s share never decreases')
    parser.add_argument('--no-filter', action='store_true')
    parser.add_argument('--thrust-margin', type=float, default=0.0)
    parser.add_argument('--margin-rule', default='stateless')
    parser.add_argument('--estimate-thrust', action='store_true',
                        help='the thrust estimate designed for the default set (x1), paired over the flight\'s own '
                             'latency plus delay')
    parser.add_argument('--time-limit', type=float, default=0.0, help='[s] 0: the problem\'s own')
    parser.add_argument('--states', choices=('walk', 'uniform'), default='walk')
    parser.add_argument('--fallback-model', default='')
    parser.add_argument('--fallback-radius', type=float, default=0.0)
    parser.add_argument('--fallback-window', type=float, default=0.0)
    parser.add_argument('--reference', action='store_true', help='also fly each landing undispersed')
    parser.add_argument('--trace', action='store_true', help='print each landing\'s true state every 0.5 s')
    parser.add_argument('--json', default='')
    args = parser.parse_args()

    from dataclasses import replace

    from dispersion_parts import part_of
    from walk_start_dispersed import walk_start_states
    from lander_guidance.baselines.laws import make_policy
    from lander_guidance.evaluation.closed_loop import LoopSettings, fly
    from lander_guidance.evaluation.metrics import evaluate_landing
    from lander_guidance.learning.policy import default_model_dir, load_policy
    from lander_sim.dispersions import default_dispersions, landing_errors, landing_seed
    from lander_sim.problems import get_problem

    problem = get_problem(args.problem)
    dnn = load_policy(default_model_dir(args.problem))
    design = default_dispersions(problem)
    if args.states == 'walk':
        states = walk_start_states(problem=problem, n=args.n, seed=args.seed)
    else:
        from lander_guidance.evaluation.offline import draw_initial_states

        states = draw_initial_states(problem_name=args.problem, n=args.n, seed=args.seed)
    indices = [int(v) for v in args.indices.split(',')] if args.indices else list(range(args.n))
    options = {'terminal_radius_tu': args.terminal_radius, 'thrust_margin': args.thrust_margin,
               'thrust_margin_rule': args.margin_rule}
    settings = LoopSettings(limits=replace(problem.episode_limits, time_limit_s=args.time_limit)) \
        if args.time_limit else None
    if args.terminal_hold:
        options['terminal_hold'] = True
    if args.terminal_reach:
        options['terminal_reach_s'] = args.terminal_reach
    if args.fallback_model:
        options.update(fallback_model=args.fallback_model, fallback_radius_tu=args.fallback_radius,
                       fallback_window_s=args.fallback_window)
    groups = ('r', 'v', 'theta', 'omega')[:len(problem.tolerance_vector)]

    def flown(x0, index, dispersions):
        estimate = {}
        if args.estimate_thrust:
            delay = 0.0 if dispersions is None else dispersions.state_latency_s + dispersions.control_delay_s
            estimate = {'thrust_estimate': design, 'thrust_estimate_delay_s': delay}
        policy = make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=100.0,
                             navigation_filter=None if args.no_filter else design, **options, **estimate)
        run = fly(problem=problem, policy=policy, initial_state=x0, dispersions=dispersions, settings=settings,
                  dispersion_seed=None if dispersions is None else landing_seed(args.seed, index))
        controls = run.controls if run.applied_controls is None else run.applied_controls
        e = evaluate_landing(problem=problem, times=run.times, states=run.states, controls=controls)
        scaled = problem.target_distances(run.states) / problem.tolerance_vector
        distance = np.linalg.norm(scaled, axis=-1)
        closest = int(np.argmin(distance))
        if args.trace:
            for k in range(0, len(run.times) - 1, 50):
                x = run.states[k]
                print(f'  t {run.times[k]:6.1f} s  d {distance[k]:7.2f} tu  x {x[0]:+.2f} z {x[1]:+8.2f} m  vx {x[2]:+.3f} '
                      f'vz {x[3]:+7.3f} m/s  θ {x[4]:+.1e} rad  ω {x[5]:+.1e} rad/s  u {run.controls[k][0]:.3f} '
                      f'{run.controls[k][1]:+.1e}', flush=True)
        inside = distance < args.terminal_radius if args.terminal_radius else np.zeros_like(distance, bool)
        return run, e, {'closest_tu': float(distance[closest]), 'closest_t_s': float(run.times[closest]),
                        'closest_groups_tu': dict(zip(groups, (float(v) for v in scaled[closest]))),
                        'closest_state': [float(v) for v in run.states[closest]],
                        'inside_radius_s': float(inside.sum() / 100.0), 'end_time_s': float(run.times[-1]),
                        'reason': run.end_reason, 'success': bool(e.success), 'cost': float(e.cost)}

    out = {'args': vars(args), 'parts': {}}
    reference = {}
    if args.reference:
        for i in indices:
            reference[i] = flown(states[i], i, None)[2]
        print(f'undispersed: {sum(r["success"] for r in reference.values())}/{len(indices)} landed', flush=True)
        out['undispersed'] = reference
    for level, part in ((float(v), p) for v in args.levels.split(',') for p in args.parts.split(',')):
        dispersions = part_of(design.scaled(level), part)
        part = f'x{level:g} {part}'
        rows = []
        for i in indices:
            _, _, row = flown(states[i], i, None if part == 'none' else dispersions)
            errors = landing_errors(dispersions=dispersions, model=problem.model, seed=landing_seed(args.seed, i))
            row.update(index=i, steering_bias=float(errors.steering_bias), thrust_scale=float(errors.thrust_scale))
            rows.append(row)
            g = ' '.join(f'{k} {v:.2f}' for k, v in row['closest_groups_tu'].items())
            print(f'{part:>12} #{i:>2} {"landed" if row["success"] else "MISS  "} {row["reason"]:<11} closest '
                  f'{row["closest_tu"]:.2f} tu at {row["closest_t_s"]:.1f} s [{g}] inside r {row["inside_radius_s"]:.1f} s'
                  f' end {row["end_time_s"]:.1f} s bias {np.degrees(row["steering_bias"]):+.4f} deg', flush=True)
        excess = [r['cost'] / reference[r['index']]['cost'] - 1.0 for r in rows
                  if r['success'] and r['index'] in reference and reference[r['index']]['success']]
        mean = f'{100 * np.mean(excess):.3f} %' if excess else '-'
        print(f'{part:>12}: {sum(r["success"] for r in rows)}/{len(rows)} landed, cost against undispersed {mean}',
              flush=True)
        out['parts'][part] = rows
    if args.json:
        with open(args.json, 'w') as handle:
            json.dump(out, handle, indent=1)


if __name__ == '__main__':
    np.seterr(all='ignore')
    main()
