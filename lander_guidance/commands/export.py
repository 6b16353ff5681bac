"""``lander export``: a model directory as an ONNX file or as C99 source, for use outside Python."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    from lander_guidance.learning.export import FORMATS

    parser = subparsers.add_parser('export', help='export a trained policy as ONNX or as C99 source')
    parser.add_argument('--model', required=True, help='model directory (model.json + weights.npz)')
    parser.add_argument('--format', required=True, choices=FORMATS, dest='fmt',
                        help='onnx: one file (opset 17, float64); c: lander_policy.h and lander_policy.c')
    parser.add_argument('--out', required=True, help='output: a file for onnx, a directory for c')
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from lander_guidance.learning.export import export_policy
    from lander_guidance.learning.policy import PolicyLoadError

    try:
        paths = export_policy(model_dir=Path(args.model), fmt=args.fmt, out=Path(args.out))
    except PolicyLoadError as error:
        print(f'lander export: {error}', file=sys.stderr)
        return 2
    except OSError as error:
        print(f'lander export: cannot write {error.filename or args.out}: {error.strerror or error}', file=sys.stderr)
        return 2
    for path in paths:
        print(path)
    return 0
