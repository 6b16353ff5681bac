"""``lander verify``: solve many initial states of a problem and check every solution, beside a direct method."""
from __future__ import annotations

import argparse
import json

from lander_guidance.commands.common import positive_int
from lander_sim.problems import PROBLEMS, get_problem


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser('verify', help='solved share, Pontryagin residuals and direct-method '
                                                  'agreement on random initial states')
    parser.add_argument('--problem', required=True, choices=sorted(PROBLEMS))
    parser.add_argument('--n', type=positive_int, default=200, help='solve attempts')
    parser.add_argument('--direct', type=int, default=10, help='states compared with direct collocation')
    parser.add_argument('--seed', type=int, default=2018)
    parser.add_argument('--states', choices=('auto', 'uniform', 'walks'), default='auto',
                        help='initial states: uniform in A, reached by random walks from the walk starts, or '
                             'auto (uniform, except walks for TVR, whose walks start from a vertical descent)')
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from lander_guidance.optimal.quality import solver_quality

    report = solver_quality(problem=get_problem(args.problem), n=args.n, direct=max(0, args.direct),
                            seed=args.seed, states=args.states)
    print(json.dumps(report, indent=1))
    return 0
