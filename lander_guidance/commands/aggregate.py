"""``lander aggregate``: rounds of on-policy data aggregation — fly, label the flown states optimally, retrain."""
from __future__ import annotations

import argparse
import json
import sys

from lander_guidance.commands.common import add_arc_structures_option, positive_int
from lander_sim.problems import AREA_LEVELS, PROBLEMS


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        'aggregate', help='on-policy data aggregation: fly the networks, solve the states they reach, retrain',
        description='Rounds of on-policy data aggregation: each round flies the current networks from starts of '
                    'the evaluation areas, solves the optimal landing from states picked along the flights, '
                    'appends those trajectories to a copy of the dataset and trains on from the previous '
                    'weights. Resumable: run the same command again after a kill.')
    parser.add_argument('--problem', required=True, choices=sorted(PROBLEMS))
    parser.add_argument('--model', required=True, metavar='DIR', help='the model that flies round 1')
    parser.add_argument('--data', required=True, metavar='FILE', help='its dataset (HDF5); copied, never changed')
    parser.add_argument('--rounds', type=positive_int, required=True, help='at most this many rounds')
    parser.add_argument('--out', required=True, metavar='DIR',
                        help='output directory: data.h5, round_<r>/, aggregate.json, model (the best one)')
    parser.add_argument('--flights', type=positive_int, default=200, help='flights per round (default 200)')
    parser.add_argument('--areas', default=None,
                        help=f'comma-separated areas the flights start in ({", ".join(AREA_LEVELS)}); default: A, '
                             'and A1, A2 for the problems with a generalisation table')
    parser.add_argument('--picks-per-flight', type=positive_int, default=12, metavar='K',
                        help='at most K optimal labels per flight, besides its start and hover pairs (default 12)')
    parser.add_argument('--epochs', type=positive_int, default=4, help='training epochs per round (default 4)')
    parser.add_argument('--aggregated-weight', type=float, default=1.0, metavar='W',
                        help='loss weight of the aggregated pairs (default 1)')
    parser.add_argument('--optimality-target', type=float, default=0.05, metavar='F',
                        help='stop once every flight lands with an optimality error at most F (default 0.05)')
    parser.add_argument('--patience', type=positive_int, default=2, help='rounds without progress before stopping')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--workers', type=positive_int, default=None,
                        help='local processes (default: all cores); not with --scheduler')
    parser.add_argument('--scheduler', default=None, metavar='ADDRESS',
                        help='fly and solve on the Dask cluster of this scheduler instead of local processes')
    parser.add_argument('--threads', type=positive_int, default=None, help='CPU threads for training (default <= 2)')
    add_arc_structures_option(parser)
    parser.add_argument('--json', action='store_true', help='print the record of every round as JSON')
    parser.add_argument('--no-progress', action='store_true')
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from lander_guidance.aggregation.picking import PickSettings
    from lander_guidance.aggregation.rounds import AggregateSettings, aggregate, default_areas

    if args.workers is not None and args.scheduler is not None:
        print('lander aggregate: --workers sets the local process pool; with --scheduler the cluster has its '
              'own workers', file=sys.stderr)
        return 2
    areas = tuple(a.strip() for a in args.areas.split(',')) if args.areas else default_areas(args.problem)
    try:
        settings = AggregateSettings(flights=args.flights, areas=areas, epochs=args.epochs,
                                     picking=PickSettings(max_states=args.picks_per_flight),
                                     aggregated_weight=args.aggregated_weight,
                                     optimality_max_target=args.optimality_target, patience=args.patience,
                                     arc_structures=args.arc_structures)
        result = aggregate(problem=args.problem, model_dir=args.model, data_path=args.data, rounds=args.rounds,
                           out_dir=args.out, seed=args.seed, settings=settings, workers=args.workers,
                           scheduler=args.scheduler, progress=not args.no_progress, threads=args.threads)
    except (ValueError, OSError) as error:
        print(f'lander aggregate: {error}', file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({'rounds': result.rounds, 'final': result.final, 'best_model': str(result.best_model),
                          'stopped': result.stopped}, indent=1))
    else:
        print(f'stopped: {result.stopped}; best model {result.best_model} copied to {result.out_dir / "model"}')
    return 0
