"""The DNN under dispersions from its walks' start states (for TVR, vertical descents: x = vx = θ = ω = 0, the rest
uniform in A), where uniform A is outside what its network was trained on.

N states uniform in ``Problem.walk_start_area`` (seed S); each flown undispersed, then under the default set × each
``--levels`` (landing i with the errors of ``landing_seed(S, i)``), bare and through the navigation filter designed
for the set (×1). No optimal solve (TVR-MOC's are slow): the cost excess is against the same landing flown
undispersed by the bare network, over the landings that land both ways.

    .venv/bin/python bench/walk_start_dispersed.py [--problem tvr-moc] [--n 5] [--seed 0] [--levels 1]
        [--terminal-radius TU] [--thrust-margin F [--margin-rule final-burn]]

``--terminal-radius``: every flight (the undispersed reference too) with the DNN law's terminal regulator
(``lander_guidance.learning.terminal``). ``--thrust-margin`` and ``--margin-rule``: every flight with the DNN law's
thrust margin (a fraction of the thrust) by that rule (``make_policy``'s ``thrust_margin``, ``thrust_margin_rule``).
"""
from __future__ import annotations

import argparse

import numpy as np


def walk_start_states(*, problem, n: int, seed: int) -> np.ndarray:
    """N initial states uniform in ``problem.walk_start_area`` (SI), by ``seed``: this bench's and
    ``bench/terminal_misses.py``'s."""
    lower, upper = problem.walk_start_area
    return np.random.default_rng(seed).uniform(lower, upper, size=(n, problem.model.n_state))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--problem', default='tvr-moc')
    parser.add_argument('--n', type=int, default=5)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--levels', default='1')
    parser.add_argument('--terminal-radius', type=float, default=0.0)
    parser.add_argument('--thrust-margin', type=float, default=0.0)
    parser.add_argument('--margin-rule', default='stateless')
    args = parser.parse_args()

    from lander_guidance.baselines.laws import make_policy
    from lander_guidance.evaluation.closed_loop import fly
    from lander_guidance.evaluation.metrics import evaluate_landing
    from lander_guidance.learning.policy import default_model_dir, load_policy
    from lander_sim.dispersions import default_dispersions, landing_seed
    from lander_sim.problems import get_problem

    problem = get_problem(args.problem)
    dnn = load_policy(default_model_dir(args.problem))
    design = default_dispersions(problem)
    states = walk_start_states(problem=problem, n=args.n, seed=args.seed)

    def flown(x0, index, dispersions, filtered):
        policy = make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=100.0,
                             navigation_filter=design if filtered else None, terminal_radius_tu=args.terminal_radius,
                             thrust_margin=args.thrust_margin, thrust_margin_rule=args.margin_rule)
        run = fly(problem=problem, policy=policy, initial_state=x0, dispersions=dispersions,
                  dispersion_seed=None if dispersions is None else landing_seed(args.seed, index))
        controls = run.controls if run.applied_controls is None else run.applied_controls
        return evaluate_landing(problem=problem, times=run.times, states=run.states, controls=controls)

    nominal = [flown(x0, i, None, False) for i, x0 in enumerate(states)]
    print(f'undispersed: {sum(e.success for e in nominal)}/{args.n} landed '
          f'({", ".join(f"#{i} {e.distance_tolerance_units:.2f} tu" for i, e in enumerate(nominal))})', flush=True)
    for level in (float(v) for v in args.levels.split(',')):
        for filtered in (False, True):
            outcomes = [flown(x0, i, design.scaled(level), filtered) for i, x0 in enumerate(states)]
            excess = [e.cost / n.cost - 1.0 for e, n in zip(outcomes, nominal) if e.success and n.success]
            label = 'filtered' if filtered else 'bare'
            mean = f'{100 * np.mean(excess):.2f} %' if excess else '-'
            print(f'x{level:g} {label:>8}: {sum(e.success for e in outcomes)}/{args.n} landed, cost against the '
                  f'undispersed landing {mean} ({", ".join(f"#{i} {e.distance_tolerance_units:.2f} tu" for i, e in enumerate(outcomes))})',
                  flush=True)


if __name__ == '__main__':
    np.seterr(all='ignore')
    main()
