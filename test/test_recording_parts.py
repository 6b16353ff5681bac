"""A recording split into parts (``SplitRecorder``): every part a complete MCAP file that an independent reader opens
alone, the parts read back as one run equal to the single-file recording, a killed last part recovered, and the
parts of an earlier recording to the same path never read as this one's."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from lander_guidance.nodes.recorder import McapRecorder, recover_mcap
from lander_guidance.nodes.recording_parts import SplitRecorder, part_path, recording_parts
from lander_guidance.nodes.run_record import read_run
from test_recorder import JOINT_STATE, _control, _state, _string

TYPES = get_typestore(Stores.ROS2_JAZZY)
TICK_NS = 10_000_000  # the messages of tick k are logged at k × 10 ms
TICKS = 100
SPLIT_AFTER_NS = 250_000_000  # 25 ticks a part: parts of ticks 0-24, 25-49, 50-74, 75-99
EPISODE_NS = (TICKS - 1) * TICK_NS + 2  # the episode message, after the last control and in the last part


def _record(recorder, ticks: range) -> None:
    for k in ticks:
        t = k * TICK_NS
        recorder.write('/lander/state', _state(k), t, t)
        recorder.write('/lander/control', _control(k), t + 1, t)


def _register(recorder) -> None:
    recorder.register('/lander/state', JOINT_STATE)
    recorder.register('/lander/control', JOINT_STATE)
    recorder.register('/lander/episode', 'std_msgs/msg/String')


def _split_run(path: Path) -> SplitRecorder:
    recorder = SplitRecorder(path, chunk_size=32 * 1024, split_after_ns=SPLIT_AFTER_NS)
    _register(recorder)
    _record(recorder, range(TICKS))
    recorder.write('/lander/episode', _string('{"reason": "touchdown"}'), EPISODE_NS, EPISODE_NS)
    recorder.close()
    return recorder


def test_part_paths_follow_the_first_file_and_a_bad_split_is_refused(tmp_path):
    path = tmp_path / 'landing.mcap'
    assert part_path(path, 0) == path
    assert part_path(path, 1) == tmp_path / 'landing.part001.mcap'
    assert part_path(path, 12) == tmp_path / 'landing.part012.mcap'
    with pytest.raises(ValueError, match='part index'):
        part_path(path, -1)
    with pytest.raises(ValueError, match='split_after_ns'):
        SplitRecorder(path, chunk_size=1024, split_after_ns=-1)


def test_every_part_is_a_complete_file_and_the_parts_read_as_the_single_file_run(tmp_path):
    single = tmp_path / 'single.mcap'
    with McapRecorder(single) as one:
        _register(one)
        _record(one, range(TICKS))
        one.write('/lander/episode', _string('{"reason": "touchdown"}'), EPISODE_NS, EPISODE_NS)
    path = tmp_path / 'split.mcap'
    recorder = _split_run(path)

    parts = recording_parts(path)
    assert parts == recorder.parts == [part_path(path, i) for i in range(4)]
    assert recorder.message_count == 2 * TICKS + 1
    for index, part in enumerate(parts):
        with open(part, 'rb') as stream:
            summary = make_reader(stream).get_summary()
        assert summary is not None and summary.statistics is not None  # closed with summary and footer
        first_tick = 25 * index
        with AnyReader([part], default_typestore=TYPES) as reader:  # an independent reader, one part alone
            states = [c for c in reader.connections if c.topic == '/lander/state']
            xs = [reader.deserialize(raw, c.msgtype).position[0] for c, _, raw in reader.messages(states)]
        assert xs == [float(k) for k in range(first_tick, first_tick + 25)]  # 0.25 s of ticks, none twice

    whole, split = read_run(single), read_run(path)
    assert not split.recovered
    np.testing.assert_array_equal(split.state_times, whole.state_times)
    np.testing.assert_array_equal(split.states, whole.states)
    np.testing.assert_array_equal(split.control_times, whole.control_times)
    np.testing.assert_array_equal(split.controls, whole.controls)
    assert split.episode == whole.episode == {'reason': 'touchdown'}


def test_a_killed_last_part_is_recovered_with_the_parts_before_it(tmp_path):
    """The last part as a SIGKILL leaves it (no summary, no footer): a copy of the file while it is written, after
    its first chunk went out. The earlier parts are read whole and the last one's written chunk recovered."""
    path = tmp_path / 'killed.mcap'
    recorder = SplitRecorder(path, chunk_size=32 * 1024, split_after_ns=SPLIT_AFTER_NS)
    _register(recorder)
    _record(recorder, range(60))  # parts 0 and 1 closed, part 2 holds ticks 50-59
    assert recorder.flush_older_than(age_ns=0, now_ns=60 * TICK_NS)
    snapshot = recorder.parts[-1].read_bytes()
    _record(recorder, range(60, 70))
    recorder.close()
    recorder.parts[-1].write_bytes(snapshot)  # the file as the kill left it

    run = read_run(path)
    assert run.recovered
    np.testing.assert_array_equal(run.states[:, 0], np.arange(60, dtype=float))  # every tick but the lost ones
    assert recover_mcap(recorder.parts[-1], tmp_path / 'alone.mcap') == 20  # ticks 50-59, state and control


def test_a_new_recording_removes_the_parts_of_an_earlier_one_to_the_same_path(tmp_path):
    path = tmp_path / 'again.mcap'
    _split_run(path)
    assert len(recording_parts(path)) == 4
    recorder = SplitRecorder(path, chunk_size=32 * 1024)  # one file this time
    assert recorder.stale_parts == [part_path(path, i) for i in range(1, 4)]
    _register(recorder)
    _record(recorder, range(10))
    recorder.close()
    assert recording_parts(path) == [path]
    np.testing.assert_array_equal(read_run(path).states[:, 0], np.arange(10, dtype=float))
