"""``lander solve``: the optimal trajectory from one initial state, by the indirect method."""
from __future__ import annotations

import argparse
import json
import sys

from lander_guidance.commands.common import parse_state
from lander_sim.problems import PROBLEMS, get_problem


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser('solve', help='solve one optimal landing (Pontryagin, multiple shooting)')
    parser.add_argument('--problem', required=True, choices=sorted(PROBLEMS))
    parser.add_argument('--x0', required=True,
                        help='initial state, comma-separated, SI units, in the order of the model\'s state '
                             '(quad: X,Z,VX,VZ,THETA; ssc: X,Z,VX,VZ,M; rwsc: X,Z,VX,VZ,THETA,M; '
                             'tvr: X,Z,VX,VZ,THETA,OMEGA,M)')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from lander_guidance.optimal.solve import IndirectSolver
    from lander_guidance.optimal.switches import switching_times

    problem = get_problem(args.problem)
    try:
        x0 = parse_state(args.x0, problem=problem)
    except ValueError as error:
        print(f'lander solve: {error}', file=sys.stderr)
        return 2
    solver = IndirectSolver(problem=problem)
    solution = solver.solve(initial_state=x0)
    summary = solution.summary()
    summary['rejected_because'] = solver.criteria.rejects(solution)
    summary['method'] = solver.last_path
    if solver.last_homotopy is not None:
        summary['homotopy_solves'] = solver.last_homotopy.solves
    summary['switching_times'] = [switch.as_dict() for switch in
                                  switching_times(shooting=solver.shooting, solution=solution)]
    if problem.note:
        summary['note'] = problem.note
    if args.json:
        print(json.dumps(summary))
    else:
        for key, value in summary.items():
            print(f'{key:>20}: {value}')
    return 0 if summary['converged'] and summary['rejected_because'] is None else 1
