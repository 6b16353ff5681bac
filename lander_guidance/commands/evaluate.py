"""``lander evaluate``: DNN-driven landings from random initial states, evaluated as in the paper."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from lander_guidance.commands.common import (add_arc_structures_option, add_fallback_option, add_terminal_option,
                                             fallback_options, positive_int, terminal_options)
from lander_sim.problems import AREA_LEVELS, PROBLEMS


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser('evaluate', help='evaluate a trained model on DNN-driven landings')
    parser.add_argument('--problem', required=True, choices=sorted(PROBLEMS))
    parser.add_argument('--model', default=None, help='model directory (default: the shipped model)')
    parser.add_argument('--n', type=positive_int, default=1000, help='number of landings')
    parser.add_argument('--seed', type=int, default=0, help='seed of the initial states')
    parser.add_argument('--area', choices=('A', 'A1', 'A2'), default='A',
                        help="initial states from A, or from the paper's extensions A1 (less A) and A2 (less A1)")
    parser.add_argument('--states-from', default=None, metavar='FILE',
                        help='initial states of the validation trajectories of this dataset (reached by random '
                             'walks, as its data were; for TVR, whose walks start from a vertical descent) '
                             'instead of uniform in an area')
    parser.add_argument('--workers', type=positive_int, default=None)
    add_arc_structures_option(parser)
    add_terminal_option(parser)
    add_fallback_option(parser)
    parser.add_argument('--records', default=None, help='write every landing as JSON lines here')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.set_defaults(handler=run)



def run(args: argparse.Namespace) -> int:
    from lander_guidance.data.store import DatasetError
    from lander_guidance.evaluation.offline import evaluate_policy
    from lander_guidance.learning.policy import PolicyLoadError, default_model_dir

    model_dir = Path(args.model) if args.model else default_model_dir(args.problem)
    try:
        options = {**(terminal_options(args) or {}), **fallback_options(args)} or None
        if options and options.get('fallback_model'):
            from lander_guidance.learning.domain_guard import check_fallback
            from lander_sim.problems import get_problem

            check_fallback(problem=get_problem(args.problem), model=options['fallback_model'], primary_dir=model_dir)
        summary, records = evaluate_policy(problem=args.problem, model_dir=model_dir, n=args.n, seed=args.seed,
                                           workers=args.workers, progress=not args.json,
                                           area_level=AREA_LEVELS[args.area], states_from=args.states_from,
                                           arc_structures=args.arc_structures,
                                           dnn_options=options)
    except (PolicyLoadError, DatasetError, ValueError) as error:
        print(f'lander evaluate: {error}', file=sys.stderr)
        return 2
    if args.records:
        with open(args.records, 'w') as f:
            for record in records:
                f.write(json.dumps(record) + '\n')
    if args.json:
        print(json.dumps(summary))
    else:
        for key, value in summary.items():
            if key != 'failures':
                print(f'{key:>32}: {value}')
        print(f'{"failures":>32}: {len(summary["failures"])}')
    return 0
