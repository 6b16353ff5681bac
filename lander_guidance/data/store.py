"""Datasets of optimal state-action pairs: one self-describing HDF5 file per problem.

Layout (format ``lander_guidance.dataset`` version 1)::

    /                      attrs: format, format_version, problem, model, model_parameters (JSON),
                                  state_columns, state_units, control_columns, control_units (JSON),
                                  seed, code_version, generator (JSON: η, pairs per trajectory, ...)
    /<split>/state         (N, n_state) float64   state of each pair, SI units (columns above)
    /<split>/control       (N, n_control) float64 optimal control u*(x) of each pair
    /<split>/time          (N,) float64 [s]       time of the pair along its trajectory
    /<split>/trajectory    (N,) int64             index of the trajectory (row of the tables below)
    /<split>/trajectories/ one row per trajectory: initial_state (T, n_state), costate0 (T, n_state),
                           final_time (T,) [s], cost (T,), walk (T,) int64, step (T,) int64

``<split>`` is ``train`` or ``validation``. Every split carries a SHA-256 of its arrays (attr
``sha256``), checked on reading: a truncated or altered file is refused with ``DatasetError``.

On-policy data (``lander aggregate``) go into groups of their own, one per round, with the layout of a split
and more columns in their table (where each trajectory starts on the flight that was picked from)::

    /aggregated/<round>    attrs: sha256, n_pairs, n_trajectories, round, model, model_sha256, seed, ...
    /aggregated/<round>/state, control, time, trajectory, trajectories/...   as a split
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import h5py
import numpy as np

FORMAT = 'lander_guidance.dataset'
FORMAT_VERSION = 1
PAIR_ARRAYS = ('state', 'control', 'time', 'trajectory')
TRAJECTORY_ARRAYS = ('initial_state', 'costate0', 'final_time', 'cost', 'walk', 'step')
AGGREGATED = 'aggregated'


class DatasetError(ValueError):
    """A dataset file that cannot be used: missing, truncated, corrupt or of another format."""


@dataclass(kw_only=True)
class Split:
    """The pairs of one split and the table of the trajectories they come from."""

    state: np.ndarray
    control: np.ndarray
    time: np.ndarray
    trajectory: np.ndarray
    trajectories: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n_pairs(self) -> int:
        return int(self.state.shape[0])

    @property
    def n_trajectories(self) -> int:
        return int(len(self.trajectories.get('final_time', ())))


def _digest(split: Split) -> str:
    sha = hashlib.sha256()
    for name in PAIR_ARRAYS:
        sha.update(np.ascontiguousarray(getattr(split, name)).tobytes())
    extra = sorted(set(split.trajectories) - set(TRAJECTORY_ARRAYS))  # the aggregated groups' own columns
    for name in (*TRAJECTORY_ARRAYS, *extra):
        if name in split.trajectories:
            sha.update(np.ascontiguousarray(split.trajectories[name]).tobytes())
    return sha.hexdigest()


def _write_split(parent: h5py.Group, name: str, split: Split) -> h5py.Group:
    group = parent.create_group(name)
    for array in PAIR_ARRAYS:
        group.create_dataset(array, data=getattr(split, array), compression='gzip', compression_opts=4)
    table = group.create_group('trajectories')
    for column, values in split.trajectories.items():
        table.create_dataset(column, data=values)
    group.attrs['sha256'] = _digest(split)
    group.attrs['n_pairs'] = split.n_pairs
    group.attrs['n_trajectories'] = split.n_trajectories
    return group


def write_dataset(path: str | Path, *, attrs: dict, splits: dict[str, Split]) -> Path:
    """Write ``splits`` and the file attributes ``attrs`` to ``path`` atomically (write, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + '.tmp')
    with h5py.File(tmp, 'w') as f:
        f.attrs['format'] = FORMAT
        f.attrs['format_version'] = FORMAT_VERSION
        for key, value in attrs.items():
            f.attrs[key] = value if isinstance(value, (str, int, float)) else json.dumps(value)
        for split_name, split in splits.items():
            _write_split(f, split_name, split)
        f.flush()
    os.replace(tmp, path)
    return path


def read_attrs(path: str | Path) -> dict:
    """The file attributes, JSON values decoded."""
    with _reading(path) as f:
        return _decode_attrs(f.attrs)


def read_split(path: str | Path, split: str = 'train') -> Split:
    """Read one split (or an aggregated group, ``'aggregated/<round>'``) and verify its checksum;
    ``DatasetError`` if anything is wrong."""
    with _reading(path) as f:
        if split not in f:
            raise DatasetError(f'{path}: no split {split!r} (has {", ".join(f.keys())})')
        group = f[split]
        try:
            loaded = Split(**{name: group[name][()] for name in PAIR_ARRAYS},
                           trajectories={k: v[()] for k, v in group['trajectories'].items()})
        except _H5_ERRORS as error:
            raise DatasetError(f'{path}: split {split!r} is incomplete or unreadable: {error}') from error
        expected = group.attrs.get('sha256')
    try:
        matches = expected is not None and _digest(loaded) == expected
    except (TypeError, ValueError) as error:  # arrays of a type the digest cannot take
        raise DatasetError(f'{path}: split {split!r} has arrays of a wrong type: {error}') from error
    if not matches:
        raise DatasetError(f'{path}: checksum of split {split!r} does not match its content (corrupt file)')
    return loaded


def aggregated_groups(path: str | Path) -> dict[str, dict]:
    """The aggregated groups of a dataset, in round order: ``'aggregated/<round>'`` -> its attributes."""
    with _reading(path) as f:
        if AGGREGATED not in f:
            return {}
        return {f'{AGGREGATED}/{name}': _decode_attrs(f[AGGREGATED][name].attrs) for name in sorted(f[AGGREGATED])}


def append_group(path: str | Path, *, name: str, split: Split, attrs: dict) -> Path:
    """Add ``split`` as the aggregated group ``name`` (``aggregated/<name>``) of the dataset at ``path``, with
    ``attrs`` (JSON where not a plain value) and its checksum; the file is copied, extended and renamed over
    the original, so a kill leaves either the old file or the new one. ``DatasetError`` if the group exists."""
    path = Path(path)
    with _reading(path) as f:
        if AGGREGATED in f and name in f[AGGREGATED]:
            raise DatasetError(f'{path}: already has the group {AGGREGATED}/{name}')
    tmp = path.with_name(path.name + '.tmp')
    shutil.copyfile(path, tmp)
    with h5py.File(tmp, 'a') as f:
        group = _write_split(f.require_group(AGGREGATED), name, split)
        for key, value in attrs.items():
            group.attrs[key] = value if isinstance(value, (str, int, float)) else json.dumps(value)
        f.flush()
    os.replace(tmp, path)
    return path


# what h5py raises on a damaged file: a truncated one, or one whose headers or chunks hold wrong bytes
_H5_ERRORS = (OSError, KeyError, ValueError, RuntimeError, TypeError, IndexError, AttributeError)


@contextmanager
def _reading(path: str | Path) -> Iterator[h5py.File]:
    """The dataset file at ``path``, open for reading; any error of a damaged file is a DatasetError."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f'{path}: no such dataset file')
    try:
        f = h5py.File(path, 'r')
    except _H5_ERRORS as error:
        raise DatasetError(f'{path}: not a readable HDF5 file (truncated or corrupt?): {error}') from error
    try:
        with f:
            if f.attrs.get('format') != FORMAT:
                raise DatasetError(f'{path}: not a {FORMAT} file')
            yield f
    except DatasetError:
        raise
    except _H5_ERRORS as error:
        raise DatasetError(f'{path}: unreadable (corrupt file?): {error!r}') from error


def _decode_attrs(raw) -> dict:
    out = {}
    for key, value in raw.items():
        if isinstance(value, bytes):
            value = value.decode()
        if isinstance(value, str):
            try:
                value = json.loads(value)
            except ValueError:
                pass
        elif isinstance(value, np.generic):
            value = value.item()
        out[key] = value
    return out
