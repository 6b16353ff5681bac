"""The dataset file's own checksum (lander_guidance.data.store): a damaged file is refused before the HDF5 library
reads it, a good one reads bit for bit, and a file written before the checksum still reads."""
from __future__ import annotations

import hashlib
import json
import logging
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from lander_guidance.data import store
from lander_guidance.data.store import (HEADER_SIZE, HEADER_TAG, DatasetError, Split, aggregated_groups, append_group,
                                        protect_dataset, read_attrs, read_split, split_checksums, write_dataset)

ATTRS = {'problem': 'quad-qc', 'seed': 1}


def _split(n: int = 60, t: int = 3, seed: int = 1) -> Split:
    """The small split of test_fuzz's dataset fixture (60 pairs, 3 trajectories): a file of 24.9 kB."""
    rng = np.random.default_rng(seed)
    return Split(state=rng.normal(size=(n, 5)), control=rng.uniform(size=(n, 2)), time=np.linspace(0, 1, n),
                 trajectory=np.repeat(np.arange(t), n // t),
                 trajectories={'initial_state': rng.normal(size=(t, 5)), 'costate0': rng.normal(size=(t, 5)),
                               'final_time': rng.uniform(1, 2, t), 'cost': rng.uniform(size=t),
                               'walk': np.zeros(t, dtype=np.int64), 'step': np.arange(t)})


def _write_old_format(path, monkeypatch, **splits):
    """A file as the writer before the file checksum wrote it (no user block; byte for byte the same file as
    commit a5de5ce's write_dataset gives for test_fuzz's split, compared when this test was written)."""
    with monkeypatch.context() as patch:
        patch.setattr(store, 'HEADER_SIZE', 0)
        patch.setattr(store, '_seal', lambda path: None)
        write_dataset(path, attrs=ATTRS, splits=splits or {'train': _split()})
    assert path.read_bytes()[:8] == store.HDF5_SIGNATURE
    return path


def _assert_same(a: Split, b: Split) -> None:
    for name in store.PAIR_ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), name
    assert a.trajectories.keys() == b.trajectories.keys()
    for name, values in a.trajectories.items():
        assert values.dtype == b.trajectories[name].dtype and values.tobytes() == b.trajectories[name].tobytes()


# Found by a seeded search over 1-8 random byte alterations of test_fuzz's small dataset, each read in a child
# (4 hangs in 4800 alterations of a file without the checksum, one crash): one byte suffices. Both recipes are
# relative to markers, so that they survive a change of layout. Read by the reader before the file checksum
# (a5de5ce), the first loops inside the HDF5 library (killed after 40 s, where a good read takes 0.4 s), the
# second crashes it (SIGSEGV).
REPRODUCERS = {
    # the size of object 1 of the global heap collection (the string of the 'format' attribute): 23 -> 217
    'global heap object size (hang)': (b'GCOL', 24, 217),
    # a byte of the root group's attribute message after the name 'problem': 1 -> 117
    'attribute message (crash)': (b'problem\x00', 9, 117),
}

_READ = """
import json, sys, time
from lander_guidance.data.store import DatasetError, read_attrs, read_split
start = time.perf_counter()
try:
    read_attrs(sys.argv[1])
    read_split(sys.argv[1], 'train')
    verdict = {'read': True}
except DatasetError as error:
    verdict = {'refused': str(error)}
verdict['seconds'] = time.perf_counter() - start
print(json.dumps(verdict))
"""


@pytest.mark.parametrize('name', sorted(REPRODUCERS))
def test_an_altered_byte_that_hangs_or_crashes_the_hdf5_library_is_refused_within_seconds(tmp_path, name):
    """Read in a child: a hang is a failure (killed after 60 s), so is a crash (a negative return code); the
    refusal names the file and the checksum, and takes under 2 s in the child (measured: 0.35 s)."""
    marker, offset, value = REPRODUCERS[name]
    path = write_dataset(tmp_path / 'altered.h5', attrs=ATTRS, splits={'train': _split()})
    raw = bytearray(path.read_bytes())
    at = raw.find(marker) + offset
    assert raw.find(marker) > HEADER_SIZE and raw[at] != value
    raw[at] = value
    path.write_bytes(bytes(raw))
    try:
        child = subprocess.run([sys.executable, '-c', _READ, str(path)], capture_output=True, text=True, timeout=60)
    except subprocess.TimeoutExpired:
        pytest.fail(f'{name}: the reader did not return within 60 s')
    assert child.returncode == 0, f'{name}: the reader died ({child.returncode}): {child.stderr[-2000:]}'
    verdict = json.loads(child.stdout.strip().splitlines()[-1])
    assert 'read' not in verdict, f'{name}: altered file read as valid'
    assert str(path) in verdict['refused'] and 'checksum of the file does not match' in verdict['refused']
    assert verdict['seconds'] < 2.0


def test_a_good_file_reads_bit_for_bit_and_carries_the_sha256_of_its_bytes(tmp_path):
    """The reference digest is hashlib's SHA-256 of the bytes after the 512-byte header."""
    split, validation = _split(), _split(30, 3, seed=2)
    path = write_dataset(tmp_path / 'good.h5', attrs=ATTRS, splits={'train': split, 'validation': validation})
    raw = path.read_bytes()
    header = raw[:HEADER_SIZE].rstrip(b'\0')
    assert header == HEADER_TAG + f'{hashlib.sha256(raw[HEADER_SIZE:]).hexdigest()} bytes={len(raw)}\n'.encode()
    _assert_same(read_split(path, 'train'), split)
    _assert_same(read_split(path, 'validation'), validation)
    assert read_attrs(path)['problem'] == 'quad-qc'
    assert list(split_checksums(path)) == ['train', 'validation']
    with h5py.File(path, 'r') as f:  # still an HDF5 file for any other reader, its superblock after the header
        assert f.userblock_size == HEADER_SIZE and f['train/state'][()].tobytes() == split.state.tobytes()


def test_an_old_format_file_still_reads_with_a_warning_and_its_split_checksums_still_count(tmp_path, monkeypatch,
                                                                                           caplog):
    split = _split()
    path = _write_old_format(tmp_path / 'old.h5', monkeypatch)
    with caplog.at_level(logging.WARNING, logger=store.__name__):
        _assert_same(read_split(path, 'train'), split)
        read_attrs(path)
    warnings = [r.getMessage() for r in caplog.records if 'without a whole-file checksum' in r.getMessage()]
    assert len(warnings) == 1 and str(path) in warnings[0]  # once per file
    with h5py.File(path, 'r+') as f:
        f['train/control'][5, 0] += 0.25
    with pytest.raises(DatasetError, match="checksum of split 'train'"):
        read_split(path, 'train')


def test_the_split_checksums_are_still_checked_behind_the_file_checksum(tmp_path):
    path = write_dataset(tmp_path / 'data.h5', attrs=ATTRS, splits={'train': _split()})
    with h5py.File(path, 'r+') as f:  # an edit through HDF5 keeps the user block, so the old file checksum
        f['train/control'][5, 0] += 0.25
    with pytest.raises(DatasetError, match='checksum of the file does not match'):
        read_split(path, 'train')
    store._seal(path)  # the file checksum made to fit the edited file: the split's own checksum still refuses it
    with pytest.raises(DatasetError, match="checksum of split 'train' does not match"):
        read_split(path, 'train')


@pytest.mark.parametrize('damage, message', [
    (lambda raw: raw[:-1], 'truncated or extended'),
    (lambda raw: raw + b'\0', 'truncated or extended'),
    (lambda raw: raw[:300], 'header .* is damaged'),
    (lambda raw: raw[:40] + b'x' + raw[41:], 'checksum of the file does not match'),  # a digit of the digest
    (lambda raw: raw[:200] + b'\1' + raw[201:], 'header .* is damaged'),  # the padding
    (lambda raw: b'L' + raw[1:], 'not a lander_guidance.dataset file'),
])
def test_a_damaged_header_or_size_is_refused_by_name(tmp_path, damage, message):
    path = write_dataset(tmp_path / 'data.h5', attrs=ATTRS, splits={'train': _split()})
    path.write_bytes(damage(path.read_bytes()))
    with pytest.raises(DatasetError, match=message) as refused:
        read_split(path, 'train')
    assert str(path) in str(refused.value)


def test_an_old_file_is_protected_in_place_or_when_a_group_is_appended(tmp_path, monkeypatch):
    split = _split()
    old = _write_old_format(tmp_path / 'old.h5', monkeypatch)
    checksums = split_checksums(old)
    assert protect_dataset(old) and not protect_dataset(old)
    assert old.read_bytes().startswith(HEADER_TAG)
    _assert_same(read_split(old, 'train'), split)
    assert split_checksums(old) == checksums and read_attrs(old) == {'format': store.FORMAT, 'format_version': 1,
                                                                     **ATTRS}
    appended = _write_old_format(tmp_path / 'appended.h5', monkeypatch)
    append_group(appended, name='round_001', split=_split(6, 3, seed=3), attrs={'round': 1})
    assert appended.read_bytes().startswith(HEADER_TAG)
    _assert_same(read_split(appended, 'train'), split)
    _assert_same(read_split(appended, 'aggregated/round_001'), _split(6, 3, seed=3))
    assert aggregated_groups(appended)['aggregated/round_001']['round'] == 1


def test_a_verified_file_is_not_hashed_again_until_it_changes(tmp_path, monkeypatch):
    """Only a file whose mtime is over 2 s old is remembered (a change within the clock's tick would keep it)."""
    path = write_dataset(tmp_path / 'data.h5', attrs=ATTRS, splits={'train': _split()})
    hashed = []
    original = store._hash_from
    monkeypatch.setattr(store, '_hash_from', lambda *args: hashed.append(args[1:]) or original(*args))
    read_split(path, 'train'), read_attrs(path)
    assert len(hashed) == 2  # just written: checked each time
    stat = path.stat()
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns - 10**10))
    read_split(path, 'train'), read_attrs(path), split_checksums(path)
    assert len(hashed) == 3
    raw = bytearray(path.read_bytes())
    raw[-1] ^= 1
    path.write_bytes(bytes(raw))
    with pytest.raises(DatasetError, match='checksum of the file'):
        read_split(path, 'train')


def test_lander_protect_adds_the_checksum_and_refuses_a_damaged_file_by_name(tmp_path, monkeypatch, capsys):
    """`lander protect FILE...`: an old file gains the checksum (and reads bit for bit), a protected one is left
    as it is, and a damaged one is a clear error (exit status 2, its name, no traceback) that leaves it unchanged."""
    from lander_guidance.cli import main

    old = _write_old_format(tmp_path / 'old.h5', monkeypatch)
    assert main(['protect', str(old)]) == 0 and 'checksum added' in capsys.readouterr().out
    assert old.read_bytes().startswith(HEADER_TAG)
    _assert_same(read_split(old, 'train'), _split())
    assert main(['protect', str(old)]) == 0 and 'already protected' in capsys.readouterr().out
    damaged = _write_old_format(tmp_path / 'damaged.h5', monkeypatch)
    damaged.write_bytes(damaged.read_bytes()[:len(damaged.read_bytes()) // 2])  # truncated
    before = damaged.read_bytes()
    assert main(['protect', str(damaged)]) == 2
    err = capsys.readouterr().err
    assert 'lander protect: ' in err and 'damaged.h5' in err and 'Traceback' not in err
    assert damaged.read_bytes() == before
