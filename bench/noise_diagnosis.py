"""Why navigation noise makes a DNN miss: the noise split by state group, the network's sensitivity to each state,
and where the misses end, bare and with the navigation filter.

The initial states and landing seeds are those of ``lander robustness --seed S``; the noise is the default set's
``navigation_sigma`` (× ``--level``), alone (no other error), on the groups named by ``--groups`` (``all``: every
state the set names; ``attitude``: θ and ω; ``translation``: x, z, vx, vz). Printed per group and guidance: success,
and per miss the closest approach (tolerance units, and |r|, |v|, |θ|, |ω| there). ``--sensitivity``: the median
over the first landing's undispersed trajectory of |∂u/∂x_i| σ_i (the control's noise from each state alone).

    .venv/bin/python bench/noise_diagnosis.py [--problem tvr-qc] [--n 20] [--seed 0] [--level 1]
                                              [--groups all,attitude,translation] [--filter | --filtered-only]
                                              [--sensitivity]
"""
from __future__ import annotations

import argparse

import numpy as np

GROUPS = {'all': None, 'attitude': ('theta', 'omega'), 'translation': ('x', 'z', 'vx', 'vz')}


def sensitivity(*, problem, dnn, x0, sigma: dict) -> None:
    from lander_guidance.evaluation.closed_loop import fly

    run = fly(problem=problem, policy=dnn, initial_state=x0)
    names = problem.model.state_names
    rows = run.states[:-1:50]
    for i, name in enumerate(names):
        if not sigma.get(name):
            continue
        h = 1e-3 * sigma[name]
        shifted = rows.copy()
        shifted[:, i] += h
        du = (np.array([dnn(x) for x in shifted]) - np.array([dnn(x) for x in rows])) / h * sigma[name]
        print(f'  sigma_{name} = {sigma[name]:.3g}: median |du1| {np.median(np.abs(du[:, 0])):.3g}, '
              f'|du2| {np.median(np.abs(du[:, 1])):.3g} rad (max {np.max(np.abs(du[:, 1])):.3g})', flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--problem', default='tvr-qc')
    parser.add_argument('--n', type=int, default=20)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--level', type=float, default=1.0)
    parser.add_argument('--groups', default='all,attitude,translation')
    parser.add_argument('--filter', action='store_true', help='also fly with the navigation filter')
    parser.add_argument('--filtered-only', action='store_true', help='fly with the navigation filter only')
    parser.add_argument('--sensitivity', action='store_true')
    args = parser.parse_args()

    from lander_guidance.baselines.laws import make_policy
    from lander_guidance.evaluation.closed_loop import fly
    from lander_guidance.evaluation.metrics import evaluate_landing
    from lander_guidance.evaluation.offline import draw_initial_states
    from lander_guidance.learning.policy import default_model_dir, load_policy
    from lander_sim.dispersions import DispersionSet, default_dispersions, landing_seed
    from lander_sim.problems import get_problem

    problem = get_problem(args.problem)
    dnn = load_policy(default_model_dir(args.problem))
    full = default_dispersions(problem)
    states = draw_initial_states(problem_name=args.problem, n=args.n, seed=args.seed)
    if args.sensitivity:
        print('network sensitivity along landing 0 (undispersed), the control noise from each state alone:')
        sensitivity(problem=problem, dnn=dnn, x0=states[0], sigma=full.scaled(args.level).navigation_sigma)
    for group in args.groups.split(','):
        names = GROUPS[group] or tuple(full.navigation_sigma)
        sigma = {k: v for k, v in full.scaled(args.level).navigation_sigma.items() if k in names}
        noise = DispersionSet(name=f'noise {group}', navigation_sigma=sigma)
        for filtered in ((True,) if args.filtered_only else (False, True) if args.filter else (False,)):
            options = {'navigation_filter': full} if filtered else {}
            misses, landed = [], 0
            for index, x0 in enumerate(states):
                policy = make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=100.0,
                                     **options)
                run = fly(problem=problem, policy=policy, initial_state=x0, dispersions=noise,
                          dispersion_seed=landing_seed(args.seed, index))
                e = evaluate_landing(problem=problem, times=run.times, states=run.states,
                                     controls=run.applied_controls)
                landed += e.success
                if not e.success:
                    omega = '' if e.distance_omega is None else f', |w| {np.degrees(e.distance_omega):.2g} deg/s'
                    misses.append(f'#{index} {run.end_reason} {e.distance_tolerance_units:.2f} tu (|r| '
                                  f'{e.distance_r:.1f} m, |v| {e.distance_v:.2f} m/s, |theta| '
                                  f'{np.degrees(e.distance_theta):.2g} deg{omega})')
            label = 'filtered' if filtered else 'bare'
            print(f'{group:>11} {label:>8}: {landed}/{len(states)} landed', flush=True)
            for miss in misses:
                print(f'             {miss}', flush=True)


if __name__ == '__main__':
    np.seterr(all='ignore')
    main()
