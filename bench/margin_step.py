"""The DNN's step with a thrust margin: the network alone, the stateless rule and the final-burn rule (one state at a
time, as ``dnn_node`` flies it), beside the final-burn rule taking its stopping throttle through the array path
(``stopping_throttle`` on one state, as it did before ``stopping_throttle_one``). Median times, measured side by side
in one run on the states of one undispersed landing, and the ratios to the network alone:
    .venv/bin/python bench/margin_step.py [--problem ssc-moc] [--margin 0.03] [--seed 0]
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from guidance_step import median_time


def array_path_final_burn(**settings):
    """A final-burn rule whose one-state stopping throttle goes through the array path (the former arithmetic)."""
    from lander_guidance.learning.final_burn import FinalBurnMarginPolicy

    policy = FinalBurnMarginPolicy(**settings)
    stopping = policy._stopping
    stopping.stopping_throttle_one = lambda state, u: float(stopping.stopping_throttle(state, u))
    return policy


def run(*, problem_name: str, margin: float, seed: int) -> dict:
    from lander_guidance.evaluation.closed_loop import fly
    from lander_guidance.evaluation.offline import draw_initial_states
    from lander_guidance.learning.final_burn import FinalBurnMarginPolicy
    from lander_guidance.learning.margin import ThrustMarginPolicy
    from lander_guidance.learning.policy import default_model_dir, load_policy
    from lander_sim.problems import get_problem

    problem = get_problem(problem_name)
    network = load_policy(default_model_dir(problem_name))
    band = problem.tolerances.position_m / 2.0  # as make_policy sets it
    states = fly(problem=problem, policy=network,
                 initial_state=draw_initial_states(problem_name=problem_name, n=1, seed=seed)[0]).states
    states = states[:: max(1, len(states) // 400)]
    laws = {
        'network': lambda: network,
        'stateless': lambda: ThrustMarginPolicy(policy=network, model=problem.model, margin=margin),
        'final-burn': lambda: FinalBurnMarginPolicy(policy=network, model=problem.model, margin=margin,
                                                    stop_band_m=band),
        'final-burn, array path': lambda: array_path_final_burn(policy=network, model=problem.model, margin=margin,
                                                             stop_band_m=band),
    }
    times = {}
    for name, make in laws.items():
        policy = make()

        def landing(policy=policy):
            if hasattr(policy, 'reset'):
                policy.reset()
            for x in states:
                policy(x)
        times[name] = median_time(landing, repeat=7, number=3) / len(states)
    same = all(np.array_equal(FinalBurnMarginPolicy(policy=network, model=problem.model, margin=margin,
                                                    stop_band_m=band)(x),
                              array_path_final_burn(policy=network, model=problem.model, margin=margin,
                                                 stop_band_m=band)(x)) for x in states)
    return {'problem': problem_name, 'states': len(states), 'step_us': {k: v * 1e6 for k, v in times.items()},
            'ratio_to_network': {k: v / times['network'] for k, v in times.items()},
            'final_burn_array_over_float': times['final-burn, array path'] / times['final-burn'],
            'same_controls': bool(same)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--problem', default='ssc-moc', choices=('ssc-moc', 'rwsc-moc', 'tvr-moc'))
    parser.add_argument('--margin', type=float, default=0.03)
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args()
    print(json.dumps(run(problem_name=args.problem, margin=args.margin, seed=args.seed), indent=2))


if __name__ == '__main__':
    main()
