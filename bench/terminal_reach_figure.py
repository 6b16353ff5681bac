"""Altitude and distance to the target against time for TVR-QC landings flown with the terminal radius alone and with
the reach added (``learning.terminal``): undispersed landings of ``lander evaluate --seed S`` (``--landings``), and
dispersed ones at ×1 of the default set through the flight options' filter and delay compensation, landing i with
the errors of ``landing_seed(S, i)`` as ``lander robustness`` flies them (``--dispersed``). One PNG.

    .venv/bin/python bench/terminal_reach_figure.py --out docs/robustness/tvr_qc_reach.png [--seed 0]
        [--landings 162] [--dispersed 16] [--radius 3] [--reach 15]
"""
from __future__ import annotations

import argparse

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', required=True)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--landings', default='162')
    parser.add_argument('--dispersed', default='16')
    parser.add_argument('--radius', type=float, default=3.0)
    parser.add_argument('--reach', type=float, default=15.0)
    args = parser.parse_args()

    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from lander_guidance.baselines.laws import make_policy
    from lander_guidance.evaluation.closed_loop import fly
    from lander_guidance.evaluation.offline import draw_initial_states
    from lander_guidance.learning.policy import default_model_dir, load_policy
    from lander_sim.dispersions import default_dispersions, landing_seed
    from lander_sim.problems import get_problem

    problem = get_problem('tvr-qc')
    dnn = load_policy(default_model_dir('tvr-qc'))
    design = default_dispersions(problem)
    cases = [(int(i), False) for i in args.landings.split(',') if i] + [(int(i), True)
                                                                       for i in args.dispersed.split(',') if i]
    states = draw_initial_states(problem_name='tvr-qc', n=1 + max(i for i, _ in cases), seed=args.seed)
    fig, axes = plt.subplots(2, len(cases), figsize=(5 * len(cases), 6), squeeze=False)
    for column, (index, dispersed) in enumerate(cases):
        for reach, style in ((0.0, 'C3'), (args.reach, 'C0')):
            options = {'terminal_radius_tu': args.radius, **({'terminal_reach_s': reach} if reach else {})}
            if dispersed:
                options.update(navigation_filter=design,
                               compensated_delay_s=design.state_latency_s + design.control_delay_s)
            policy = make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=100.0, **options)
            run = fly(problem=problem, policy=policy, initial_state=states[index],
                      dispersions=design if dispersed else None,
                      dispersion_seed=landing_seed(args.seed, index) if dispersed else None)
            inside = [problem.in_success_region(s) for s in run.states]
            entry = int(np.argmax(inside)) if any(inside) else len(run.times) - 1
            label = (f'radius {args.radius:g} tu' + (f' + reach {reach:g} s' if reach else '')
                     + f': in at {run.times[entry]:.1f} s')
            axes[0, column].plot(run.times[:entry + 1], run.states[:entry + 1, 1], style, label=label)
            axes[1, column].semilogy(run.times[:entry + 1],
                                     problem.tolerance_units_distance(run.states[:entry + 1]), style)
        where = 'x1 default set, flight options' if dispersed else 'undispersed'
        axes[0, column].set(title=f'TVR-QC landing {index}, seed {args.seed} ({where})', ylabel='altitude z [m]')
        axes[0, column].legend(fontsize=8)
        axes[1, column].axhline(args.radius, color='grey', lw=0.8, ls='--')
        axes[1, column].set(xlabel='time [s] (to the first entry)', ylabel='distance to the target [tu]')
        for axis in axes[:, column]:
            axis.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f'written: {args.out}')


if __name__ == '__main__':
    main()
