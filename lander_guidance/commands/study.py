"""``lander study``: the paper's nonlinearity and depth tables, one network per cell under a stated budget.

Every cell trains one control's network on a random subset of the train split's trajectories for at most
``--max-epochs`` epochs, and its MAE is taken on the whole validation split. Cells are kept in
``OUT/cells`` as they finish, the cell in training checkpointed every epoch: an interrupted study (SIGKILL
included) resumes losing at most that epoch, and the tables (``OUT/nonlinearity_table.md``,
``OUT/depth_table.md``) are rewritten from the cells of the same budget.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from lander_guidance.commands.common import positive_int

TABLES = ('nonlinearity', 'depth')  # repeated from learning.study so that building the parser does not import it


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        'study', help="the paper's nonlinearity and depth tables (validation MAE per architecture)",
        description="Train the networks of the paper's nonlinearity and depth tables (SSC-MOC u2, QUAD-QC u2, "
                    'RWSC-MOC u1 and u2) under one budget and write the tables beside the paper\'s values.')
    parser.add_argument('--tables', default=','.join(TABLES), help=f'comma-separated: {", ".join(TABLES)}')
    parser.add_argument('--data', default='data/paper',
                        help='folder with the datasets <problem>.h5 (quad_qc.h5, ssc_moc.h5, rwsc_moc.h5)')
    parser.add_argument('--out', default='runs/study', help='folder for the cells and the tables')
    parser.add_argument('--train-trajectories', type=positive_int, default=10_000,
                        help='random training trajectories per problem (default 10,000: 1M pairs)')
    parser.add_argument('--max-epochs', type=positive_int, default=30, help='epochs per network (default 30)')
    parser.add_argument('--preset', choices=('default', 'paper'), default='default')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--workers', type=positive_int, default=2,
                        help='networks trained at once, one CPU thread each (default 2)')
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from lander_guidance.data.store import DatasetError
    from lander_guidance.learning.study import (StudyBudget, StudyError, budget_text, depth_table,
                                                nonlinearity_table, run_study)

    tables = [name.strip() for name in args.tables.split(',') if name.strip()]
    if not tables or any(name not in TABLES for name in tables):
        print(f'lander study: --tables takes {", ".join(TABLES)}, not {args.tables!r}', file=sys.stderr)
        return 2
    budget = StudyBudget(train_trajectories=args.train_trajectories, max_epochs=args.max_epochs,
                         preset=args.preset, seed=args.seed)

    def progress(cell, record, done, total):
        print(f'[{done}/{total}] {cell.name}: MAE {record["validation_mae"]} ({record["epochs"]} epochs, '
              f'{record["train_time_s"]:.0f} s)', file=sys.stderr, flush=True)

    try:
        records = run_study(tables=tables, data_dir=args.data, out_dir=args.out, budget=budget,
                            workers=args.workers, on_cell=progress)
    except (StudyError, DatasetError, ValueError, OSError) as error:
        print(f'lander study: {error}', file=sys.stderr)
        return 2
    out = Path(args.out)
    for name, render in (('nonlinearity', nonlinearity_table), ('depth', depth_table)):
        if name in tables:
            text = render(records) + '\n' + budget_text(records)
            (out / f'{name}_table.md').write_text(text)
            print(text)
    return 0
