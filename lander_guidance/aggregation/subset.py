"""An aggregated group with the trajectories of some picking reasons left out (``bench/aggregated_subset.py``):
to train on part of a round's labels, for instance without the optimal landings from near the target."""
from __future__ import annotations

import numpy as np

from lander_guidance.data.store import Split

ADDED_ATTRS = ('sha256', 'n_pairs', 'n_trajectories')  # written again by ``append_group``


def without_reasons(split: Split, *, reasons: list[str] | tuple[str, ...], drop: list[str] | tuple[str, ...]) -> Split:
    """``split`` (an aggregated group: its table has the column ``reason``, an index into ``reasons``) without
    the trajectories whose reason is in ``drop``: their pairs and their rows of the table, the pairs' trajectory
    index renumbered to the rows kept, in order. ``ValueError`` for a reason not in ``reasons``."""
    unknown = sorted(set(drop) - set(reasons))
    if unknown:
        raise ValueError(f'unknown reasons {unknown} (the group has {list(reasons)})')
    dropped = [reasons.index(name) for name in drop]
    keep_row = ~np.isin(np.asarray(split.trajectories['reason']), dropped)
    rows = np.flatnonzero(keep_row)
    renumber = np.full(keep_row.size, -1, dtype=np.int64)
    renumber[rows] = np.arange(rows.size)
    keep_pair = keep_row[split.trajectory]
    return Split(state=split.state[keep_pair], control=split.control[keep_pair], time=split.time[keep_pair],
                 trajectory=renumber[split.trajectory[keep_pair]].astype(split.trajectory.dtype),
                 trajectories={name: column[rows] for name, column in split.trajectories.items()})
