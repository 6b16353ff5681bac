"""``lander train``: fit one network per control on a dataset and write the model directory."""
from __future__ import annotations

import argparse
import sys

from lander_guidance.commands.common import positive_int
from lander_guidance.learning.policy import HIDDEN, OUTPUTS  # numpy only: the parser does not import torch
from lander_sim.problems import PROBLEMS


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        'train', help='train the guidance networks on optimal state-action pairs',
        description='Train one network per control on a dataset of optimal pairs and write a model directory.')
    parser.add_argument('--problem', required=True, choices=sorted(PROBLEMS))
    parser.add_argument('--data', required=True, help='dataset file (HDF5) of the problem')
    parser.add_argument('--extra-data', action='append', default=[], metavar='FILE',
                        help='another dataset of the problem whose train split is fitted too (repeatable; '
                             'the validation split stays that of --data)')
    parser.add_argument('--out', required=True, help='model directory to write (replaced atomically)')
    parser.add_argument('--preset', choices=('default', 'paper', 'finetune'), default='default',
                        help="'paper': SGD lr 1e-3, momentum 0.9, batch 8; 'default': faster Adam schedule; "
                             "'finetune': the default from lr 1e-3, at most 10 epochs (with --init-model)")
    parser.add_argument('--init-model', default=None, metavar='DIR',
                        help='train on from this model of the problem (its architecture and normalisation)')
    parser.add_argument('--aggregated-weight', type=float, default=1.0, metavar='W',
                        help="loss weight of the pairs of the dataset's aggregated groups (lander aggregate)")
    parser.add_argument('--layers', type=positive_int, default=5, help='hidden layers (default 5)')
    parser.add_argument('--units', type=positive_int, default=32, help='units per hidden layer (default 32)')
    parser.add_argument('--hidden', choices=HIDDEN, default='relu', help='hidden activation')
    parser.add_argument('--output', default=None,
                        help=f'output activation ({"|".join(OUTPUTS)}) for all controls, or per control as '
                             "'u1=tanh,u2=bounded'; default: bounded for bounded controls")
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--max-epochs', type=positive_int, default=None, help='cap on the epochs per network')
    parser.add_argument('--time-limit', type=float, default=None, metavar='S',
                        help='wall-time limit per network [s]')
    parser.add_argument('--threads', type=positive_int, default=None, help='CPU threads for training (default <= 2)')
    parser.add_argument('--near-target-weight', type=float, default=1.0, metavar='W',
                        help='loss weight of the pairs near the target (default 1: none)')
    parser.add_argument('--near-target-radius', type=float, default=5.0, metavar='D',
                        help='"near": within D tolerance units of the target (default 5)')
    parser.add_argument('--no-progress', '--quiet', dest='no_progress', action='store_true', help='no progress bars')
    parser.set_defaults(handler=run)


def parse_output(text: str | None) -> str | dict[str, str] | None:
    """'bounded' -> 'bounded'; 'u1=tanh,u2=bounded' -> {'u1': 'tanh', 'u2': 'bounded'}."""
    if text is None or '=' not in text:
        return text
    pairs = [item.split('=', 1) for item in text.split(',') if item.strip()]
    if any(len(pair) != 2 for pair in pairs):
        raise ValueError(f'bad --output {text!r}')
    return {name.strip(): value.strip() for name, value in pairs}


def run(args: argparse.Namespace) -> int:
    from lander_guidance.data.store import DatasetError
    from lander_guidance.learning.train import train_policy  # torch is imported only for this command

    try:
        result = train_policy(problem=args.problem, data_path=args.data, out_dir=args.out, preset=args.preset,
                              layers=args.layers, units=args.units, hidden=args.hidden,
                              output=parse_output(args.output), seed=args.seed, max_epochs=args.max_epochs,
                              time_limit_s=args.time_limit, progress=not args.no_progress, threads=args.threads,
                              near_target_weight=args.near_target_weight,
                              near_target_radius=args.near_target_radius, extra_data=tuple(args.extra_data),
                              init_model=args.init_model, aggregated_weight=args.aggregated_weight)
    except (DatasetError, ValueError, OSError) as error:
        print(f'lander train: {error}', file=sys.stderr)
        return 2
    for name, mae in result.validation_mae.items():
        shown = 'n/a (diverged)' if mae is None else f'{mae:.6g}'
        print(f'{name}: validation MAE {shown}  ({result.epochs[name]} epochs, {result.train_time_s[name]:.1f} s)')
    print(f'model written to {result.out_dir}')
    if result.interrupted:
        untrained = [name for name, epochs in result.epochs.items() if epochs == 0]
        note = f'; not trained (initial weights): {", ".join(untrained)}' if untrained else ''
        print(f'training was interrupted: the model holds the best weights so far{note}', file=sys.stderr)
        return 130
    return 0
