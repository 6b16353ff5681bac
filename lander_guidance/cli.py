"""The ``lander`` command: one subcommand per stage of the pipeline."""
from __future__ import annotations

import argparse
import importlib
import sys

from lander_guidance.commands.common import attach_negative_values

# subcommand name -> module under lander_guidance.commands with register(subparsers) and run(args) -> int
SUBCOMMANDS = ('solve', 'verify', 'generate', 'coverage', 'train', 'study', 'evaluate', 'aggregate', 'report',
               'run', 'campaign', 'export', 'robustness', 'protect')


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='lander', description='Optimal landing guidance by deep neural networks.')
    subparsers = parser.add_subparsers(dest='command', required=True)
    for name in SUBCOMMANDS:
        module = importlib.import_module(f'lander_guidance.commands.{name}')
        module.register(subparsers)
    return parser


def parse_arguments(argv: list[str] | None = None) -> argparse.Namespace:
    """The parsed command line (default ``sys.argv[1:]``); a value may begin with a minus: ``--x0 -3,10,...``."""
    return build_parser().parse_args(attach_negative_values(sys.argv[1:] if argv is None else argv))


def main(argv: list[str] | None = None) -> int:
    """Run one subcommand; Ctrl-C (exit status 130) and SIGTERM (143) stop it and the nodes it started."""
    from lander_guidance.nodes.supervisor import Terminated, interrupt_on_sigterm

    args = parse_arguments(argv)
    try:
        with interrupt_on_sigterm():
            return int(args.handler(args) or 0)
    except Terminated:
        print('terminated', file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print('interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
