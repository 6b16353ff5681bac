"""``lander protect``: give datasets written before the whole-file checksum that checksum
(``lander_guidance.data.store.protect_dataset``), so that a damaged copy is refused instead of hanging the reader."""
from __future__ import annotations

import argparse
import sys


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser('protect', help='add the whole-file checksum to datasets written without it')
    parser.add_argument('data', nargs='+', help='dataset files (HDF5) written by lander generate or aggregate')
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Each file: every group's checksum verified, then rewritten with the whole-file checksum (write, then rename);
    exit status 2 at the first file that cannot be read or is damaged (the ones before it stay protected)."""
    from lander_guidance.data.store import protect_dataset

    for path in args.data:
        try:
            rewritten = protect_dataset(path)
        except (OSError, ValueError) as error:  # DatasetError included
            print(f'lander protect: {error}', file=sys.stderr)
            return 2
        print(f'{path}: ' + ('checksum added' if rewritten else 'already protected'))
    return 0
