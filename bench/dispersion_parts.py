"""Which part of a dispersion set makes a guidance law fail: the law flown with each part of the set alone.

The initial states are those of ``lander robustness --seed S`` (``draw_initial_states``), landing i with the errors
of ``landing_seed(S, i)``, so a part alone draws the same constant errors as in the whole set. Per part: success,
the end reasons, and for each failure its closest approach (tolerance units, |r - r_f| [m], |v - v_f| [m/s]) and
the true state where the run ended (crash: below the floor; time limit: where it hovers or drifts).
    .venv/bin/python bench/dispersion_parts.py [--problem ssc-moc] [--n 20] [--seed 0] [--level 1]
                                               [--parts noise,latency,...] [--law dnn] [--json FILE]
                                               [--thrust-margin 0.03]
"""
from __future__ import annotations

import argparse
import json
from dataclasses import replace

import numpy as np

PARTS = ('none', 'all', 'noise', 'latency', 'delay', 'thrust', 'steering', 'mass', 'isp', 'gravity')
_FIELDS = {'latency': ('state_latency_s',), 'delay': ('control_delay_s',), 'thrust': ('thrust_scale_sigma',),
           'steering': ('steering_bias_sigma', 'steering_scale_sigma'), 'mass': ('mass_sigma',),
           'isp': ('isp_sigma',), 'gravity': ('gravity_sigma',)}


def part_of(dispersions, part: str):
    """The set with only ``part`` kept (``all``: the whole set; ``none``: no dispersions)."""
    from lander_sim.dispersions import DispersionSet

    if part == 'none':
        return DispersionSet(name='none')
    if part == 'all':
        return dispersions
    if part == 'noise':
        return DispersionSet(name='noise', navigation_sigma=dict(dispersions.navigation_sigma))
    return replace(DispersionSet(name=part), **{f: getattr(dispersions, f) for f in _FIELDS[part]})


def run(*, problem_name: str, n: int, seed: int, level: float, parts: list[str], law: str,
        guidance: dict | None = None) -> dict:
    from lander_guidance.baselines.laws import make_policy
    from lander_guidance.evaluation.closed_loop import fly
    from lander_guidance.evaluation.metrics import evaluate_landing
    from lander_guidance.evaluation.offline import draw_initial_states
    from lander_guidance.learning.policy import default_model_dir, load_policy
    from lander_sim.dispersions import default_dispersions, landing_seed
    from lander_sim.problems import get_problem

    problem = get_problem(problem_name)
    dnn = load_policy(default_model_dir(problem_name)) if law == 'dnn' else None
    full = default_dispersions(problem).scaled(level)
    states = draw_initial_states(problem_name=problem_name, n=n, seed=seed)
    out = {}
    for part in parts:
        dispersions = part_of(full, part)
        flights = []
        for index, x0 in enumerate(states):
            policy = make_policy(law=law, problem=problem, dnn=dnn, optimal=None, control_rate_hz=100.0,
                                 **(guidance or {}))
            run_ = fly(problem=problem, policy=policy, initial_state=x0, dispersions=dispersions,
                       dispersion_seed=landing_seed(seed, index))
            e = evaluate_landing(problem=problem, times=run_.times, states=run_.states,
                                 controls=run_.applied_controls)
            flights.append({'index': index, 'success': e.success, 'reason': run_.end_reason,
                            'closest_tu': e.distance_tolerance_units, 'closest_r_m': e.distance_r,
                            'closest_v_m_s': e.distance_v, 'end_time_s': float(run_.times[-1]),
                            'end_state': [float(v) for v in run_.states[-1]],
                            'propellant_or_cost': e.cost})
        failures = [f for f in flights if not f['success']]
        out[part] = {'success_rate': sum(f['success'] for f in flights) / len(flights),
                     'end_reasons': {r: sum(f['reason'] == r for f in flights)
                                     for r in sorted({f['reason'] for f in flights})},
                     'failures': failures}
        costs = [f['propellant_or_cost'] for f in flights]
        out[part]['cost_mean'] = float(np.mean(costs))
        out[part]['costs'] = costs
        print(f'{part:>9}: {100 * out[part]["success_rate"]:5.1f} %  {out[part]["end_reasons"]}  mean cost '
              f'{out[part]["cost_mean"]:.6g}', flush=True)
        for f in failures:
            state = ', '.join(f'{v:.4g}' for v in f['end_state'])
            print(f'           #{f["index"]:>2} {f["reason"]:<10} closest {f["closest_tu"]:.2f} tu '
                  f'(|r| {f["closest_r_m"]:.1f} m, |v| {f["closest_v_m_s"]:.2f} m/s), end at {f["end_time_s"]:.1f} s: '
                  f'({state})', flush=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--problem', default='ssc-moc')
    parser.add_argument('--n', type=int, default=20)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--level', type=float, default=1.0, help='× the default set')
    parser.add_argument('--parts', default=','.join(PARTS))
    parser.add_argument('--law', default='dnn')
    parser.add_argument('--thrust-margin', type=float, default=0.0, help='the DNN flown with this thrust margin')
    parser.add_argument('--json', default=None)
    args = parser.parse_args()
    parts = [p.strip() for p in args.parts.split(',') if p.strip()]
    unknown = sorted(set(parts) - set(PARTS))
    if unknown:
        parser.error(f'unknown part(s) {", ".join(unknown)}; known: {", ".join(PARTS)}')
    result = run(problem_name=args.problem, n=args.n, seed=args.seed, level=args.level, parts=parts, law=args.law,
                 guidance={'thrust_margin': args.thrust_margin})
    if args.json:
        with open(args.json, 'w') as f:
            json.dump({'problem': args.problem, 'n': args.n, 'seed': args.seed, 'level': args.level,
                       'law': args.law, 'parts': result}, f, indent=1)


if __name__ == '__main__':
    np.seterr(all='ignore')
    main()
