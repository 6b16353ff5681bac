"""``lander generate``: optimal state-action datasets by random walks."""
from __future__ import annotations

import argparse
import sys

from lander_guidance.data.walks import RESCUES, WalkSettings
from lander_sim.problems import AREA_LEVELS, PROBLEMS, get_problem


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser('generate', help='generate an optimal state-action dataset (HDF5)')
    parser.add_argument('--problem', required=True, choices=sorted(PROBLEMS))
    parser.add_argument('--trajectories', type=int, required=True, help='training trajectories')
    parser.add_argument('--validation-trajectories', type=int, default=None,
                        help='validation trajectories from independent walks (default: trajectories / 9)')
    parser.add_argument('--out', required=True, help='output HDF5 file')
    parser.add_argument('--workers', type=int, default=None,
                        help='local processes (default: all cores); not with --scheduler')
    parser.add_argument('--scheduler', default=None, metavar='ADDRESS',
                        help='run the walks on the Dask cluster of this scheduler (e.g. tcp://host:8786) '
                             'instead of local processes; its workers need lander_guidance installed')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--walk-length', type=int, default=300, help='maximum trajectories per walk')
    parser.add_argument('--eta', type=float, default=0.02, help='walk step, fraction of each range of A')
    parser.add_argument('--rescue', choices=RESCUES, default=None,
                        help="how a failed warm walk step is retried before the walk ends (default: the "
                             "problem's own; bench/walk_rescue.py measures what the retries rescue)")
    parser.add_argument('--area', choices=('A', 'A1', 'A2'), default='A',
                        help='where the walks start and stay: the initial area A (default), or the whole of A1 '
                             'or A2, the generalisation areas (A included), for data beyond A')
    parser.add_argument('--no-progress', action='store_true')
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from lander_guidance.data.generate import generate_dataset

    if args.trajectories < 1 or (args.workers is not None and args.workers < 1):
        print('lander generate: --trajectories and --workers must be positive', file=sys.stderr)
        return 2
    if args.workers is not None and args.scheduler is not None:
        print('lander generate: --workers sets the local process pool; with --scheduler the cluster has its '
              'own workers', file=sys.stderr)
        return 2
    if args.area != 'A' and not get_problem(args.problem).area_extension:
        print(f'lander generate: {args.problem} has no area {args.area}', file=sys.stderr)
        return 2
    validation = args.validation_trajectories
    if validation is None:
        validation = max(1, round(args.trajectories / 9))
    try:
        path = generate_dataset(problem=args.problem, trajectories=args.trajectories,
                                validation_trajectories=validation, out=args.out, workers=args.workers,
                                seed=args.seed, settings=WalkSettings(eta=args.eta, max_length=args.walk_length,
                                                      rescue=args.rescue or get_problem(args.problem).walk_rescue,
                                                      area_level=AREA_LEVELS[args.area]),
                                progress=not args.no_progress, scheduler=args.scheduler)
    except ValueError as error:
        print(f'lander generate: {error}', file=sys.stderr)
        return 2
    print(path)
    return 0
