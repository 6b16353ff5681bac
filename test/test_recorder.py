"""McapRecorder: read-back by two independent readers, schemas, and recovery of a SIGKILLed recording."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
from rosbags.typesys import Stores, get_typestore

from lander_guidance.nodes.recorder import (McapRecorder, recover_mcap, ros2msg_schema, schema_starts_with_stamp,
                                            stamp_ns_from_cdr)
from lander_guidance.nodes.run_record import read_run

ROOT = Path(__file__).resolve().parents[1]
JOINT_STATE = 'sensor_msgs/msg/JointState'
# Test messages are serialized by an independent CDR implementation (the nodes record the bytes DDS delivers).
TYPES = get_typestore(Stores.ROS2_JAZZY)
_EMPTY = np.array([], dtype=float)


def _time(k: int):
    sec, nanosec = divmod(k * 10_000_000, 1_000_000_000)
    return TYPES.types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec)


def _joint_state(k: int, *, names, position=_EMPTY, effort=_EMPTY) -> bytes:
    header = TYPES.types['std_msgs/msg/Header'](stamp=_time(k), frame_id='landing_site')
    msg = TYPES.types[JOINT_STATE](header=header, name=list(names), position=np.asarray(position, float),
                                   velocity=_EMPTY, effort=np.asarray(effort, float))
    return bytes(TYPES.serialize_cdr(msg, JOINT_STATE))


def _state(k: int) -> bytes:
    return _joint_state(k, names=('x', 'z', 'vx', 'vz', 'theta'), position=[float(k), 10.0 - 0.01 * k, 0.0, -0.1, 0.001 * k])


def _control(k: int) -> bytes:
    return _joint_state(k, names=('u1', 'u2'), effort=[0.5, -0.01 * k])


def _clock(k: int) -> bytes:
    return bytes(TYPES.serialize_cdr(TYPES.types['rosgraph_msgs/msg/Clock'](clock=_time(k)), 'rosgraph_msgs/msg/Clock'))


def _string(text: str) -> bytes:
    return bytes(TYPES.serialize_cdr(TYPES.types['std_msgs/msg/String'](data=text), 'std_msgs/msg/String'))


def _write_run(path: Path, n: int) -> None:
    with McapRecorder(path) as rec:
        rec.register('/lander/state', JOINT_STATE, ros2msg_schema(JOINT_STATE))
        rec.register('/lander/control', JOINT_STATE, ros2msg_schema(JOINT_STATE))
        rec.register('/lander/episode', 'std_msgs/msg/String', ros2msg_schema('std_msgs/msg/String'))
        rec.register('/clock', 'rosgraph_msgs/msg/Clock', None)
        for k in range(n):
            t = k * 10_000_000
            rec.write('/clock', _clock(k), t, t)
            rec.write('/lander/state', _state(k), t, t)
            rec.write('/lander/control', _control(k), t + 1, t)
        rec.write('/lander/episode', _string('{"reason": "touchdown", "t": 1.0}'), n * 10**7, n * 10**7)
        rec.close()  # explicit close, then the context manager's: safe twice


def test_schema_text_follows_the_ros2msg_layout():
    text = ros2msg_schema(JOINT_STATE)
    assert text.startswith(Path(sys.prefix, 'share/sensor_msgs/msg/JointState.msg').read_text().rstrip('\n')[:40])
    assert text.count('=' * 80 + '\nMSG: std_msgs/Header\n') == 1
    assert text.count('=' * 80 + '\nMSG: builtin_interfaces/Time\n') == 1
    assert text.count('MSG: ') == 2
    assert schema_starts_with_stamp(text) and schema_starts_with_stamp(ros2msg_schema('rosgraph_msgs/Clock'))
    assert not schema_starts_with_stamp(ros2msg_schema('std_msgs/msg/String'))
    assert stamp_ns_from_cdr(_state(123)) == 1_230_000_000
    with pytest.raises(FileNotFoundError):
        ros2msg_schema('no_such_pkg/msg/Nothing')


def test_write_then_read_back_with_two_readers(tmp_path):
    path = tmp_path / 'run.mcap'
    _write_run(path, 50)
    decoded = list(read_ros2_messages(str(path), topics=['/lander/state']))
    assert len(decoded) == 50
    assert decoded[7].ros_msg.position[0] == 7.0 and decoded[7].ros_msg.name == ['x', 'z', 'vx', 'vz', 'theta']

    from rosbags.highlevel import AnyReader
    with AnyReader([path], default_typestore=TYPES) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == {'/lander/state': 50, '/lander/control': 50, '/clock': 50, '/lander/episode': 1}
        connections = [c for c in reader.connections if c.topic == '/lander/control']
        controls = [reader.deserialize(raw, c.msgtype).effort for c, _, raw in reader.messages(connections)]
    np.testing.assert_allclose(np.array(controls)[:, 1], -0.01 * np.arange(50))

    run = read_run(path)
    assert not run.recovered and run.state_names == ('x', 'z', 'vx', 'vz', 'theta')
    assert run.states.shape == (50, 5) and run.controls.shape == (50, 2)
    np.testing.assert_allclose(run.state_times, 0.01 * np.arange(50), atol=1e-12)
    np.testing.assert_allclose(run.control_times, run.state_times)
    assert run.episode == {'reason': 'touchdown', 't': 1.0}


WRITER = r'''
import sys, time
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from lander_guidance.nodes.recorder import McapRecorder
rec = McapRecorder(sys.argv[1])
rec.register('/lander/state', 'sensor_msgs/msg/JointState')
k = 0
while True:
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
    msg.name = ['x', 'z', 'vx', 'vz', 'theta']
    msg.position = [float(k), 1.0, 2.0, 3.0, 4.0]
    rec.write('/lander/state', serialize_message(msg), time.time_ns(), k * 1_000_000)
    if k == 200:
        print('writing', flush=True)
    k += 1
    time.sleep(0.001)
'''


def test_killed_writer_leaves_a_recoverable_file(tmp_path):
    path, fixed = tmp_path / 'killed.mcap', tmp_path / 'fixed.mcap'
    env = dict(os.environ, PYTHONPATH=str(ROOT), ROS_DOMAIN_ID='0', ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    writer = subprocess.Popen([sys.executable, '-c', WRITER, str(path)], stdout=subprocess.PIPE, env=env)
    try:
        assert writer.stdout.readline().strip() == b'writing'
        time.sleep(1.5)
    finally:
        writer.send_signal(signal.SIGKILL)
        writer.wait()
    killed_at_ns = time.time_ns()
    with open(path, 'rb') as f, pytest.raises(Exception):
        list(make_reader(f).iter_messages())  # no footer: the ordinary reader refuses it

    count = recover_mcap(path, fixed)
    assert count > 500
    values = [m.ros_msg.position[0] for m in read_ros2_messages(str(fixed))]
    assert values == [float(k) for k in range(count)]  # a gap-free prefix
    last_log_ns = max(m.log_time_ns for m in read_ros2_messages(str(fixed)))
    assert killed_at_ns - last_log_ns < 0.5e9  # all but the last fraction of a second

    from rosbags.rosbag2 import Reader
    with Reader(fixed) as reader:
        assert sum(1 for _ in reader.messages()) == count

    run = read_run(path)
    assert run.recovered and run.states.shape == (count, 5)


def test_a_partly_filled_chunk_is_written_once_its_oldest_message_is_old_enough(tmp_path):
    """Ten states (under 2 KiB, far from a 32 KiB chunk) logged 10 ms apart: ``flush_older_than`` writes nothing
    while the oldest is younger than the age, then the whole chunk; a copy of the file as a kill would leave it (no
    footer) then recovers all ten. Without it the file holds no message until 32 KiB have come."""
    path = tmp_path / 'live.mcap'
    recorder = McapRecorder(path)
    recorder.register('/lander/state', JOINT_STATE)
    t0 = 1_000_000_000_000
    for k in range(10):
        recorder.write('/lander/state', _state(k), t0 + k * 10_000_000, t0 + k * 10_000_000)
    age_ns, last_ns = 250_000_000, t0 + 90_000_000
    assert recorder.pending_since_ns == t0
    assert not recorder.flush_older_than(age_ns=age_ns, now_ns=t0 + age_ns - 1)
    copy = tmp_path / 'copy.mcap'
    copy.write_bytes(path.read_bytes())
    assert recover_mcap(copy, tmp_path / 'none.mcap') == 0  # the chunk is still in memory
    assert recorder.flush_older_than(age_ns=age_ns, now_ns=t0 + age_ns)
    assert recorder.pending_since_ns is None and not recorder.flush_older_than(age_ns=age_ns, now_ns=last_ns + age_ns)
    copy.write_bytes(path.read_bytes())
    assert recover_mcap(copy, tmp_path / 'fixed.mcap') == 10
    values = [m.ros_msg.position[0] for m in read_ros2_messages(str(tmp_path / 'fixed.mcap'))]
    assert values == [float(k) for k in range(10)]
    recorder.write('/lander/state', _state(10), last_ns + 10_000_000, last_ns + 10_000_000)
    assert recorder.pending_since_ns == last_ns + 10_000_000  # a new chunk begins with the next message
    recorder.close()
    assert sum(1 for _ in read_ros2_messages(str(path))) == 11


def test_a_campaign_recording_is_cut_at_its_episode_stamps_and_a_gap_is_refused():
    """split_landings: landing i is the states stamped start_t_i ... start_t_i + ticks_i / rate (all three from
    its episode message), times from 0;
    a landing whose states are not all in the recording is refused, not silently shortened."""
    from lander_guidance.nodes.run_record import RunRecord, split_landings

    rate = 100.0
    times = np.concatenate((np.arange(4) / rate, (5 + np.arange(3)) / rate))  # ticks 0-3, then 5-7
    states = np.arange(7, dtype=float)[:, None] * np.ones((1, 2))
    episodes = ({'episode': 0, 'start_t': 0.0, 'ticks': 3, 'control_rate_hz': rate},
                {'episode': 1, 'start_t': 0.05, 'ticks': 2, 'control_rate_hz': rate})
    record = RunRecord(state_times=times, states=states, state_names=('a', 'b'), control_times=times[[0, 1, 2, 4, 5]],
                       controls=np.zeros((5, 1)), control_names=('u',), episode=episodes[-1], episodes=episodes)
    first, second = split_landings(record)
    np.testing.assert_allclose(first.state_times, [0.0, 0.01, 0.02, 0.03])
    np.testing.assert_allclose(second.states[:, 0], [4.0, 5.0, 6.0])
    np.testing.assert_allclose(second.state_times, [0.0, 0.01, 0.02], atol=1e-12)
    assert second.control_times.shape == (2,)
    gap = RunRecord(state_times=np.delete(times, 5), states=np.delete(states, 5, axis=0), state_names=('a', 'b'),
                    control_times=times, controls=np.zeros((7, 1)), control_names=('u',), episodes=episodes)
    with pytest.raises(ValueError, match='landing 1: 2 states recorded, 3 published'):
        split_landings(gap)
