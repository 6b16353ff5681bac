"""The JointState CDR codec against rclpy's own serialization, both ways, and on bad bytes."""
from __future__ import annotations

import struct

import numpy as np
import pytest

from lander_sim.joint_state_cdr import (JointStateLayout, JointStateReader, decode_joint_state,
                                                   encode_joint_state)

CASES = [
    dict(sec=12, nanosec=340_000_000, frame_id='landing_site', name=('x', 'z', 'vx', 'vz', 'theta'),
         position=(1.5, -2.0, 3.25, 4.0, 1e-300)),
    dict(sec=0, nanosec=999_999_999, frame_id='', name=(), position=()),
    dict(sec=-3, nanosec=7, frame_id='wé', name=('u1', 'u2'), effort=(0.05, -1.0)),
    dict(sec=1, nanosec=2, frame_id='abc', name=('a', 'bcd', ''), position=(1.0,), velocity=(2.0, 3.0),
         effort=(float('inf'), float('nan'), -0.0)),
]


def _message(case: dict):
    from sensor_msgs.msg import JointState
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = case['sec'], case['nanosec']
    msg.header.frame_id = case['frame_id']
    msg.name = list(case['name'])
    for field in ('position', 'velocity', 'effort'):
        setattr(msg, field, list(case.get(field, ())))
    return msg


def _fields(msg) -> tuple:
    return (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id, tuple(msg.name),
            tuple(msg.position), tuple(msg.velocity), tuple(msg.effort))


def _same(a: tuple, b: tuple) -> bool:
    return a[:4] == b[:4] and all(np.array_equal(np.array(x), np.array(y), equal_nan=True) for x, y in zip(a[4:], b[4:]))


@pytest.mark.parametrize('case', CASES)
def test_encoding_reads_back_in_rclpy_and_rclpy_bytes_decode(case):
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    data = encode_joint_state(**case)
    assert _same(_fields(deserialize_message(data, JointState)), _fields(_message(case)))
    decoded = decode_joint_state(bytes(serialize_message(_message(case))))
    assert _same((decoded.sec, decoded.nanosec, decoded.frame_id, decoded.name, decoded.position,
                  decoded.velocity, decoded.effort), _fields(_message(case)))
    assert repr(decode_joint_state(data)) == repr(decode_joint_state(data + bytes(8)))  # trailing bytes: not read


def test_big_endian_messages_decode():
    body = struct.pack('>iI', 5, 6) + struct.pack('>I', 2) + b'a\x00' + b'\x00\x00' + struct.pack('>I', 1)
    body += struct.pack('>I', 2) + b'u\x00' + b'\x00\x00' + struct.pack('>I', 1) + struct.pack('>d', 0.25)
    body += struct.pack('>II', 0, 0)
    msg = decode_joint_state(b'\x00\x00\x00\x00' + body)
    assert (msg.sec, msg.nanosec, msg.frame_id, msg.name, msg.position) == (5, 6, 'a', ('u',), (0.25,))
    assert msg.velocity == msg.effort == ()


def test_a_layout_encodes_the_same_bytes_and_recognises_only_its_own():
    state = JointStateLayout(frame_id='landing_site', name=('x', 'z', 'vx', 'vz', 'theta'), field='position',
                             n_values=5)
    control = JointStateLayout(frame_id='landing_site', name=('u1', 'u2'), field='effort', n_values=2)
    values = (1.0, -2.5, 3.0, 1e-9, -0.125)
    data = state.encode(4, 5, values)
    assert data == encode_joint_state(sec=4, nanosec=5, frame_id='landing_site', name=state.name, position=values)
    assert state.decode(data) == (4, 5, values) and control.decode(data) is None
    assert control.decode(control.encode(1, 2, [0.5, -0.5])) == (1, 2, (0.5, -0.5))
    other = encode_joint_state(sec=4, nanosec=5, frame_id='landing_site', name=state.name, position=values,
                               velocity=(1.0,))
    assert state.decode(other) is None and state.decode(data[:-1]) is None
    with pytest.raises(ValueError, match='field'):
        JointStateLayout(frame_id='', name=(), field='names', n_values=0)


def test_the_reader_gives_what_the_full_decoding_gives():
    reader = JointStateReader('effort')
    mine = JointStateLayout(frame_id='f', name=('u1', 'u2'), field='effort', n_values=2)
    messages = [mine.encode(1, 2, (0.5, 0.25)), encode_joint_state(sec=3, nanosec=4, name=('a',), effort=(1.0,)),
                mine.encode(5, 6, (0.1, 0.2)), encode_joint_state(sec=7, nanosec=8, position=(1.0,), effort=(2.0,)),
                mine.encode(9, 10, (0.3, 0.4)), mine.encode(11, 12, (0.5, 0.6))]
    for data in messages:
        assert reader(data) == decode_joint_state(data)


def test_bad_bytes_are_a_value_error_never_another_exception():
    data = encode_joint_state(**CASES[0])
    for end in range(len(data)):  # every truncation
        with pytest.raises(ValueError):
            decode_joint_state(data[:end])
    rng = np.random.default_rng(0)
    for _ in range(2000):
        noise = bytearray(data)
        for i in rng.integers(4, len(data), size=3):
            noise[i] = int(rng.integers(0, 256))
        try:
            decode_joint_state(bytes(noise))
        except ValueError:
            pass
    with pytest.raises(ValueError, match='encapsulation'):
        decode_joint_state(b'\x00\x07\x00\x00' + data[4:])
