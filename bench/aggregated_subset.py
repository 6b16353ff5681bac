"""A dataset whose aggregated groups leave out the trajectories of some picking reasons: ``--base`` (the replay
data, copied) with each group of ``--data`` (a ``lander aggregate`` data.h5) less ``--drop``
(``aggregation.subset.without_reasons``), appended with its attributes and a new checksum; then ``lander train
--data OUT --init-model ... --preset finetune`` trains on it as on the aggregation's file.

    .venv/bin/python bench/aggregated_subset.py --data data/agg/tvr_qc/data.h5 --base data/small/tvr_qc.h5 \
        --drop near-target,hover --out data/agg/far/data.h5
"""
from __future__ import annotations

import argparse
import shutil
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--data', required=True, type=Path, help="the aggregation's dataset (its groups are read)")
    parser.add_argument('--base', required=True, type=Path, help='the dataset copied as the new one (train, validation)')
    parser.add_argument('--drop', required=True, help='comma-separated reasons, e.g. near-target,hover')
    parser.add_argument('--out', required=True, type=Path)
    args = parser.parse_args()

    from lander_guidance.aggregation.subset import ADDED_ATTRS, without_reasons
    from lander_guidance.data.store import aggregated_groups, append_group, read_split

    drop = [name for name in args.drop.split(',') if name]
    groups = aggregated_groups(args.data)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(args.out.name + '.tmp')
    shutil.copyfile(args.base, tmp)
    for name, attrs in groups.items():
        split = read_split(args.data, name)
        kept = without_reasons(split, reasons=attrs['reasons'], drop=drop)
        append_group(tmp, name=name.split('/', 1)[1], split=kept,
                     attrs={**{k: v for k, v in attrs.items() if k not in ADDED_ATTRS}, 'dropped_reasons': drop})
        print(f'{name}: {split.n_trajectories} -> {kept.n_trajectories} trajectories, '
              f'{split.n_pairs} -> {kept.n_pairs} pairs')
    tmp.replace(args.out)


if __name__ == '__main__':
    main()
