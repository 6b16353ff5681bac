"""``lander coverage``: how well a dataset's random walks cover the initialization area A (figure + numbers)."""
from __future__ import annotations

import argparse
import json
import sys


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser('coverage', help="plot a dataset's coverage of the initialization area A")
    parser.add_argument('--data', required=True, help='dataset (HDF5) written by lander generate')
    parser.add_argument('--out', required=True, help='output PNG')
    parser.add_argument('--split', default='train', help='split to plot (default: train)')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from lander_guidance.data.coverage import COVERAGE_BINS, coverage_report

    try:
        path, fractions = coverage_report(dataset_path=args.data, out_png=args.out, split=args.split)
    except ValueError as error:  # DatasetError included
        print(f'lander coverage: {error}', file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({'png': str(path), 'split': args.split, 'bins': COVERAGE_BINS, 'coverage': fractions}))
        return 0
    print(path)
    for name, fraction in fractions.items():
        print(f'{name:>12}: {fraction:.2f} of the range of A covered ({COVERAGE_BINS} bins)')
    return 0
