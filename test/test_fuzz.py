"""Property-based fuzzing (hypothesis) of what reads outside input: the JointState codec, the guidance node's state
and control checks, the policy loader and the dataset reader. Each accepts what is well formed and refuses
anything else with its own documented error (ValueError, PolicyLoadError, DatasetError) and a message; nothing
else escapes, and no refused input yields a non-finite control."""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lander_guidance.data.store import DatasetError, Split, read_split, write_dataset
from lander_guidance.learning.policy import PolicyLoadError, load_policy
from lander_guidance.nodes.guidance_checks import StaleStateWatch, check_control, check_state
from lander_sim.joint_state_cdr import JointStateLayout, JointStateReader, decode_joint_state, encode_joint_state
from lander_sim.problems import get_problem
from ros_helpers import write_random_model

MODEL = get_problem('quad-qc').model
NAMES = tuple(MODEL.state_names)
FAST = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
FILES = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)
texts = st.text(alphabet=st.characters(blacklist_categories=('Cs',), blacklist_characters='\x00'), max_size=12)
joint_states = st.fixed_dictionaries({
    'sec': st.integers(-2**31, 2**31 - 1), 'nanosec': st.integers(0, 2**32 - 1), 'frame_id': texts,
    'name': st.lists(texts, max_size=7).map(tuple),
    'position': st.lists(any_float, max_size=7).map(tuple), 'velocity': st.lists(any_float, max_size=3).map(tuple),
    'effort': st.lists(any_float, max_size=3).map(tuple)})


def _same_values(a, b) -> bool:
    return len(a) == len(b) and np.array_equal(np.array(a, dtype=float), np.array(b, dtype=float), equal_nan=True)


def _same_message(fields: dict, msg) -> bool:
    return ((msg.sec, msg.nanosec, msg.frame_id, msg.name) == tuple(fields[k] for k in ('sec', 'nanosec', 'frame_id', 'name'))
            and all(_same_values(fields[k], getattr(msg, k)) for k in ('position', 'velocity', 'effort')))


# ------------------------------------------------------------------------------------------------ CDR codec

@FAST
@given(joint_states)
def test_every_joint_state_survives_the_round_trip(fields):
    data = encode_joint_state(**fields)
    assert _same_message(fields, decode_joint_state(data))
    reader = JointStateReader('position')
    assert _same_message(fields, reader(data)) and _same_message(fields, reader(data))  # the layout path too


@FAST
@given(st.binary(max_size=300))
def test_random_bytes_decode_or_raise_value_error(data):
    try:
        msg = decode_joint_state(data)
    except ValueError as error:
        assert str(error)
    else:
        assert isinstance(msg.name, tuple) and all(isinstance(v, float) for v in msg.position)


@FAST
@given(joint_states, st.data())
def test_a_truncated_or_altered_message_is_refused_or_read_as_a_well_formed_one(fields, data):
    encoded = bytearray(encode_joint_state(**fields))
    cut = data.draw(st.integers(0, len(encoded) - 1))
    with pytest.raises(ValueError):
        decode_joint_state(bytes(encoded[:cut]))  # every field is read: a cut anywhere is noticed
    position = data.draw(st.integers(0, len(encoded) - 1))
    encoded[position] = data.draw(st.integers(0, 255))
    for read in (decode_joint_state, JointStateReader('position')):
        try:
            read(bytes(encoded))
        except ValueError as error:
            assert str(error)


@FAST
@given(st.binary(max_size=200), st.lists(any_float, min_size=5, max_size=5))
def test_a_fixed_layout_recognises_only_its_own_messages(data, values):
    layout = JointStateLayout(frame_id='landing_site', name=NAMES, field='position', n_values=5)
    decoded = layout.decode(data)
    if decoded is not None:  # then the general decoder reads the same message
        msg = decode_joint_state(data)
        assert (msg.sec, msg.nanosec, msg.name) == (decoded[0], decoded[1], NAMES)
        assert _same_values(msg.position, decoded[2])
    sec, nanosec, read = layout.decode(layout.encode(3, 4, values))
    assert (sec, nanosec) == (3, 4) and _same_values(read, values)


# ------------------------------------------------------------------------------------------------ state checks

@FAST
@given(joint_states)
def test_state_check_accepts_exactly_the_finite_states_of_the_model(fields):
    checked = check_state(encode_joint_state(**fields), read=JointStateReader('position'), state_names=NAMES)
    well_formed = (len(fields['position']) == 5 and fields['name'] in ((), NAMES)
                   and all(math.isfinite(v) for v in fields['position']))
    assert checked.ok == well_formed
    if checked.ok:
        assert checked.x.shape == (5,) and np.all(np.isfinite(checked.x))
    else:
        assert checked.problem and checked.x is None


@FAST
@given(st.binary(max_size=300))
def test_state_check_never_raises_on_random_bytes(data):
    checked = check_state(data, read=JointStateReader('position'), state_names=NAMES)
    assert checked.ok or checked.problem
    if checked.ok:
        assert np.all(np.isfinite(checked.x))


@pytest.fixture(scope='module')
def random_policy(tmp_path_factory):
    return load_policy(write_random_model(tmp_path_factory.mktemp('policy') / 'model'))


@FAST
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=5, max_size=5))
def test_any_accepted_state_gets_a_finite_control_within_the_bounds(random_policy, values):
    """Even far outside the envelope (up to ±1.8e308), where the network's sums overflow: a control is either
    finite and clipped, or refused; a NaN never reaches the publisher."""
    with np.errstate(all='ignore'):
        checked = check_control(random_policy(np.array(values)), lower=MODEL.control_lower, upper=MODEL.control_upper)
    if checked.u is None:
        assert 'non-finite' in checked.problem
    else:
        assert np.all(np.isfinite(checked.u))
        assert np.all(checked.u >= MODEL.control_lower) and np.all(checked.u <= MODEL.control_upper)


@FAST
@given(st.lists(any_float, max_size=4))
def test_control_check_publishes_only_finite_controls_of_the_right_size(output):
    checked = check_control(output, lower=MODEL.control_lower, upper=MODEL.control_upper)
    valid = len(output) == 2 and all(math.isfinite(v) for v in output)
    assert (checked.u is not None) == valid
    if valid:
        np.testing.assert_array_equal(checked.u, np.clip(output, MODEL.control_lower, MODEL.control_upper))
    else:
        assert checked.problem


@FAST
@given(st.lists(st.tuples(st.booleans(), st.floats(0.0, 2.0)), max_size=40))
def test_the_stale_watch_reports_each_outage_once_and_its_end_once(events):
    """A sequence of (a state came?, wall time step [s]) with a 0.5 s timeout: 'stale' and 'fresh' alternate,
    'stale' exactly when the silence first exceeds 0.5 s, and no control is due while stale."""
    watch, now, reported = StaleStateWatch(timeout_s=0.5, now=0.0), 0.0, []
    for state_came, step in events:
        now += step
        if state_came:
            watch.seen(now)
        event = watch.update(now)
        if event:
            reported.append(event)
        assert watch.stale(now) == (watch.last_state is None or now - watch.last_state > 0.5)
    assert all(a != b for a, b in zip(reported, reported[1:]))  # alternate: one warning per outage
    assert reported[:1] in ([], ['stale'])
    assert watch.outages == reported.count('stale')


# ------------------------------------------------------------------------------------------------ policy files

@pytest.fixture(scope='module')
def good_model(tmp_path_factory):
    return write_random_model(tmp_path_factory.mktemp('good') / 'model')


def _copy(good: Path, target: Path) -> Path:
    if target.exists():
        shutil.rmtree(target)
    shutil.copytree(good, target)
    return target


def _loads_or_refuses(path: Path) -> None:
    """load_policy gives a policy with finite controls or refuses with PolicyLoadError naming the model."""
    try:
        policy = load_policy(path)
    except PolicyLoadError as error:
        assert str(path) in str(error) or 'network' in str(error) or ':' in str(error)
        return
    u = policy(np.array(get_problem('quad-qc').default_initial_state))
    assert np.all(np.isfinite(u))


@FILES
@given(st.sampled_from(['model.json', 'weights.npz']), st.binary(max_size=400))
def test_random_bytes_for_a_model_file_are_refused(good_model, tmp_path, name, data):
    model = _copy(good_model, tmp_path / 'model')
    (model / name).write_bytes(data)
    with pytest.raises(PolicyLoadError, match=name.replace('.', r'\.') + '|not valid JSON|not a lander'):
        load_policy(model)


@FILES
@given(st.sampled_from(['model.json', 'weights.npz']), st.floats(0.0, 0.999))
def test_a_truncated_model_file_is_refused(good_model, tmp_path, name, fraction):
    model = _copy(good_model, tmp_path / 'model')
    data = (model / name).read_bytes()
    end = len(data.rstrip()) - 1  # the last byte that matters (model.json's closing brace; its newline does not)
    (model / name).write_bytes(data[:int(fraction * end)])
    with pytest.raises(PolicyLoadError):
        load_policy(model)


json_values = st.recursive(st.none() | st.booleans() | st.integers(-3, 40) | st.floats(-1e3, 1e3) | texts,
                           lambda inner: st.lists(inner, max_size=4) | st.dictionaries(texts, inner, max_size=3),
                           max_leaves=8)


def _paths(doc, prefix=()):
    """Every (path, value) in a JSON document."""
    yield prefix, doc
    if isinstance(doc, dict):
        for key, value in doc.items():
            yield from _paths(value, (*prefix, key))
    elif isinstance(doc, list):
        for i, value in enumerate(doc):
            yield from _paths(value, (*prefix, i))


@FILES
@given(st.data())
def test_any_field_of_model_json_replaced_is_loaded_consistently_or_refused(good_model, tmp_path, data):
    """Wrong shapes, types and values in model.json (layer sizes, normalisation, bounds, names, ...)."""
    model = _copy(good_model, tmp_path / 'model')
    doc = json.loads((model / 'model.json').read_text())
    paths = [p for p, _ in _paths(doc) if p]
    path = data.draw(st.sampled_from(paths))
    parent = doc
    for key in path[:-1]:
        parent = parent[key]
    if data.draw(st.booleans()) and isinstance(parent, dict):
        del parent[path[-1]]
    else:
        parent[path[-1]] = data.draw(json_values)
    (model / 'model.json').write_text(json.dumps(doc))
    _loads_or_refuses(model)


@FILES
@given(st.data())
def test_weights_of_wrong_shape_or_type_are_refused(good_model, tmp_path, data):
    model = _copy(good_model, tmp_path / 'model')
    with np.load(model / 'weights.npz') as npz:
        arrays = {key: npz[key] for key in npz.files}
    key = data.draw(st.sampled_from(sorted(arrays)))
    original = arrays[key].shape
    shape = tuple(data.draw(st.lists(st.integers(0, 9), max_size=3)))
    kind = data.draw(st.sampled_from(['float', 'int', 'str', 'bool', 'complex', 'missing']))
    if kind == 'missing':
        del arrays[key]
    else:
        values = data.draw(st.lists(st.floats(-5, 5), min_size=int(np.prod(shape)), max_size=int(np.prod(shape))))
        arrays[key] = np.array(values, dtype=float).reshape(shape).astype(
            {'float': float, 'int': int, 'str': str, 'bool': bool, 'complex': complex}[kind])
    np.savez(model / 'weights.npz', **arrays)
    same = kind in ('float', 'int', 'bool') and shape == original  # a legitimate change of values
    if same:
        _loads_or_refuses(model)
    else:
        with pytest.raises(PolicyLoadError):
            load_policy(model)


# ------------------------------------------------------------------------------------------------ datasets

@pytest.fixture(scope='module')
def dataset(tmp_path_factory):
    rng = np.random.default_rng(1)
    n, t = 60, 3
    split = Split(state=rng.normal(size=(n, 5)), control=rng.uniform(size=(n, 2)), time=np.linspace(0, 1, n),
                  trajectory=np.repeat(np.arange(t), n // t),
                  trajectories={'initial_state': rng.normal(size=(t, 5)), 'costate0': rng.normal(size=(t, 5)),
                                'final_time': rng.uniform(1, 2, t), 'cost': rng.uniform(size=t),
                                'walk': np.zeros(t, dtype=np.int64), 'step': np.arange(t)})
    path = write_dataset(tmp_path_factory.mktemp('data') / 'small.h5', attrs={'problem': 'quad-qc', 'seed': 1},
                         splits={'train': split})
    return path, split


@FILES
@given(st.binary(max_size=2000))
def test_random_bytes_are_not_a_dataset(tmp_path, data):
    path = tmp_path / 'random.h5'
    path.write_bytes(data)
    with pytest.raises(DatasetError, match='random.h5'):
        read_split(path, 'train')


@FILES
@given(st.floats(0.0, 0.999))
def test_a_truncated_dataset_is_refused(dataset, tmp_path, fraction):
    source, _ = dataset
    path = tmp_path / 'cut.h5'
    data = source.read_bytes()
    path.write_bytes(data[:int(fraction * len(data))])
    with pytest.raises(DatasetError, match='cut.h5'):
        read_split(path, 'train')


# read in a child process: altered HDF5 metadata can crash the HDF5 library (a segmentation fault) or make it loop
# for ever, which no Python code can catch; the file's own checksum, checked before HDF5 reads the file, is what
# keeps both away (test_store.py has one byte of each)
_READ_ALTERED = """
import json, sys
import numpy as np
from lander_guidance.data.store import DatasetError, read_attrs, read_split
path, reference = sys.argv[1], sys.argv[2]
try:
    read_attrs(path)
    loaded = read_split(path, 'train')
except DatasetError as error:
    print(json.dumps({'refused': str(error)}))
    sys.exit(0)
with np.load(reference) as original:
    same = all(np.array_equal(getattr(loaded, name), original[name]) for name in ('state', 'control', 'time', 'trajectory'))
print(json.dumps({'same': bool(same)}))
"""


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_a_dataset_with_altered_bytes_is_refused_or_read_unchanged(dataset, tmp_path, data):
    """Refused with a message naming the file, or, where the alterations left every byte as it was, read exactly
    as written. A loop inside the HDF5 library (the child killed after 60 s, where a read takes about 0.5 s) or a
    crash there (the child killed by a signal) is a failure. Before the file checksum, 4 of 5,000 seeded
    alterations of this file (1-8 random bytes each) hung and 1 crashed; since, none of 20,000, nor of 200 drawn
    here (5 hypothesis seeds)."""
    source, original = dataset
    raw = bytearray(source.read_bytes())
    for _ in range(data.draw(st.integers(1, 8))):
        raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    path = tmp_path / 'altered.h5'
    path.write_bytes(bytes(raw))
    reference = tmp_path / 'original.npz'
    np.savez(reference, **{name: getattr(original, name) for name in ('state', 'control', 'time', 'trajectory')})
    try:  # at the lowest priority: a child looping inside the HDF5 library must not starve the tests beside it
        child = subprocess.run([sys.executable, '-c', _READ_ALTERED, str(path), str(reference)], capture_output=True,
                               text=True, timeout=60, preexec_fn=lambda: os.nice(19))
    except subprocess.TimeoutExpired:
        pytest.fail(f'the reader did not return within 60 s (a loop inside the HDF5 library?) on {path}')
    assert child.returncode >= 0, f'the reader crashed (signal {-child.returncode}): {child.stderr[-2000:]}'
    assert child.returncode == 0, child.stderr[-2000:]  # no other exception escapes the reader
    verdict = json.loads(child.stdout.strip().splitlines()[-1])
    assert verdict.get('same', True), 'altered data were read as if valid'
    assert 'refused' not in verdict or str(path) in verdict['refused']
    assert 'refused' in verdict or bytes(raw) == source.read_bytes(), 'an altered file was read'
