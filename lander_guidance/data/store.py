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

The whole file is checksummed too, before the HDF5 library reads any of it: the file starts with a 512-byte user
block (which HDF5 skips; its superblock follows at byte 512) holding one line of ASCII, NUL-padded::

    lander_guidance.dataset sha256=<64 hex digits of SHA-256 of bytes 512..end> bytes=<file size>\n

Altered HDF5 metadata can make the library loop for ever or crash (seen: one byte of the size of a global heap
object, in a file of 24 kB), which no check after opening can catch; a file whose size or digest does not match
is refused with ``DatasetError`` instead. The check costs one SHA-256 of the file per process (0.11 s for 100 MB
here, about 0.9 GB/s from the page cache; a progress bar from 1 GB on). Files written before this header (their
HDF5 signature at byte 0) still read, with a logged warning that they are not protected; ``protect_dataset``
(``lander protect FILE...``) rewrites one with the header, and ``append_group`` does so on the way. Older versions of this code read the new
files too (HDF5 finds the superblock after the user block), without the file check.

On-policy data (``lander aggregate``) go into groups of their own, one per round, with the layout of a split
and more columns in their table (where each trajectory starts on the flight that was picked from)::

    /aggregated/<round>    attrs: sha256, n_pairs, n_trajectories, round, model, model_sha256, seed, ...
    /aggregated/<round>/state, control, time, trajectory, trajectories/...   as a split
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import sys
import time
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
HEADER_SIZE = 512  # bytes of the user block that holds the whole-file checksum (HDF5's smallest user block)
HEADER_TAG = b'lander_guidance.dataset sha256='
HDF5_SIGNATURE = b'\x89HDF\r\n\x1a\n'
_CHUNK = 8 << 20  # bytes hashed at a time
_PROGRESS_FROM = 1 << 30  # files from this size [bytes] show a progress bar while their checksum is verified

log = logging.getLogger(__name__)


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
    with h5py.File(tmp, 'w', userblock_size=HEADER_SIZE) as f:
        f.attrs['format'] = FORMAT
        f.attrs['format_version'] = FORMAT_VERSION
        for key, value in attrs.items():
            f.attrs[key] = value if isinstance(value, (str, int, float)) else json.dumps(value)
        for split_name, split in splits.items():
            _write_split(f, split_name, split)
        f.flush()
    _seal(tmp)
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
    if _is_protected(path):
        shutil.copyfile(path, tmp)
    else:  # written before the whole-file checksum: rewritten with it
        _copy_protected(path, tmp)
    with h5py.File(tmp, 'a') as f:
        group = _write_split(f.require_group(AGGREGATED), name, split)
        for key, value in attrs.items():
            group.attrs[key] = value if isinstance(value, (str, int, float)) else json.dumps(value)
        f.flush()
    _seal(tmp)
    os.replace(tmp, path)
    return path


def protect_dataset(path: str | Path) -> bool:
    """Rewrite a dataset written before the whole-file checksum with it (every group's checksum verified
    first; the same groups, arrays and attributes; written, then renamed over the original). ``False`` if it
    had the checksum already; ``DatasetError`` for a damaged file."""
    path = Path(path)
    with _reading(path) as f:
        protected = _is_protected(path)
        groups = [name for name in f if name != AGGREGATED] + [f'{AGGREGATED}/{name}' for name in f.get(AGGREGATED, ())]
    if protected:
        return False
    for name in groups:
        read_split(path, name)
    tmp = path.with_name(path.name + '.tmp')
    _copy_protected(path, tmp)
    _seal(tmp)
    os.replace(tmp, path)
    return True


def split_checksums(path: str | Path) -> dict[str, str]:
    """The top-level groups of a dataset in file order, each with its ``sha256`` attribute ('' for none)."""
    with _reading(path) as f:
        return {name: str(f[name].attrs.get('sha256', '')) for name in f}


# what h5py raises on a damaged file: a truncated one, or one whose headers or chunks hold wrong bytes
_H5_ERRORS = (OSError, KeyError, ValueError, RuntimeError, TypeError, IndexError, AttributeError)


def _header(sha256: str, size: int) -> bytes:
    line = HEADER_TAG + f'{sha256} bytes={size}\n'.encode()
    return line + bytes(HEADER_SIZE - len(line))


def _hash_from(handle, start: int, size: int, desc: str) -> str:
    """SHA-256 of bytes ``start``..``size`` of the open file ``handle``; a progress bar for a large file."""
    sha = hashlib.sha256()
    handle.seek(start)
    bar = None
    if size >= _PROGRESS_FROM:
        from tqdm import tqdm
        bar = tqdm(total=size - start, desc=desc, unit='B', unit_scale=True, file=sys.stderr, disable=None)
    try:
        while chunk := handle.read(_CHUNK):
            sha.update(chunk)
            if bar is not None:
                bar.update(len(chunk))
    finally:
        if bar is not None:
            bar.close()
    return sha.hexdigest()


def _seal(path: Path) -> None:
    """Write the whole-file checksum into the user block of the just-written HDF5 file at ``path``."""
    with open(path, 'r+b') as handle:
        size = os.fstat(handle.fileno()).st_size
        head = handle.read(HEADER_SIZE)  # empty, or the checksum of the file this one was copied from
        if head != bytes(HEADER_SIZE) and not head.startswith(HEADER_TAG):
            raise DatasetError(f'{path}: no {HEADER_SIZE}-byte user block to hold the file checksum')
        digest = _hash_from(handle, HEADER_SIZE, size, f'checksum {path.name}')
        handle.seek(0)
        handle.write(_header(digest, size))


def _copy_protected(source: Path, destination: Path) -> None:
    """Copy the dataset at ``source`` into a new HDF5 file at ``destination`` that has room for the file checksum."""
    with h5py.File(source, 'r') as src, h5py.File(destination, 'w', userblock_size=HEADER_SIZE) as dst:
        for key, value in src.attrs.items():
            dst.attrs[key] = value
        for name in src:
            src.copy(src[name], dst, name=name)


def _is_protected(path: Path) -> bool:
    with open(path, 'rb') as handle:
        return handle.read(len(HEADER_TAG)) == HEADER_TAG


# files whose whole-file checksum matched, by path: (device, inode, size, mtime [ns]) then; a file is only
# remembered once its mtime is 2 s old, so that a change after the check gets another mtime
_verified: dict[str, tuple[int, int, int, int]] = {}
_warned: set[str] = set()


def _verify_file(path: Path) -> None:
    """Refuse, before HDF5 reads it, a file whose whole-file checksum does not match its bytes; a file written
    before the checksum passes with a warning (once per path)."""
    try:
        handle = open(path, 'rb')
    except OSError as error:
        raise DatasetError(f'{path}: cannot be opened: {error}') from error
    with handle:
        stat = os.fstat(handle.fileno())
        key = (stat.st_dev, stat.st_ino, stat.st_size, stat.st_mtime_ns)
        if _verified.get(str(path)) == key:
            return
        head = handle.read(HEADER_SIZE)
        if head.startswith(HDF5_SIGNATURE):
            if str(path) not in _warned:
                _warned.add(str(path))
                log.warning('%s: written without a whole-file checksum: a damaged file may hang or crash the HDF5 '
                            'library instead of being refused (`lander protect FILE` adds '
                            'the checksum)', path)
            return
        if not head.startswith(HEADER_TAG):
            raise DatasetError(f'{path}: not a {FORMAT} file (neither its checksum header nor an HDF5 signature '
                               'at the start)')
        try:
            fields = dict(item.split('=', 1) for item in head.rstrip(b'\0').decode('ascii').split()[1:])
            expected, size = fields['sha256'], int(fields['bytes'])
        except (UnicodeDecodeError, ValueError, KeyError) as error:
            raise DatasetError(f'{path}: the checksum header in its first {HEADER_SIZE} bytes is damaged '
                               f'(corrupt file)') from error
        if len(expected) != 64 or head != _header(expected, size):
            raise DatasetError(f'{path}: the checksum header in its first {HEADER_SIZE} bytes is damaged '
                               f'(corrupt file)')
        if stat.st_size != size:
            raise DatasetError(f'{path}: checksum of the file does not match its content (corrupt file): '
                               f'{stat.st_size} bytes, written with {size} (truncated or extended)')
        try:
            found = _hash_from(handle, HEADER_SIZE, stat.st_size, f'verify {path.name}')
        except OSError as error:
            raise DatasetError(f'{path}: cannot be read: {error}') from error
    if found != expected:
        raise DatasetError(f'{path}: checksum of the file does not match its content (corrupt file): '
                           f'SHA-256 {found}, written with {expected}')
    if time.time() - stat.st_mtime_ns / 1e9 > 2.0:
        _verified[str(path)] = key


@contextmanager
def _reading(path: str | Path) -> Iterator[h5py.File]:
    """The dataset file at ``path``, open for reading, once its whole-file checksum matched; any error of a
    damaged file is a DatasetError."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f'{path}: no such dataset file')
    _verify_file(path)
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
