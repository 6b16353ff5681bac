"""``sensor_msgs/JointState`` to and from its CDR bytes (pure: ``struct`` only, no rclpy).

The lockstep nodes publish and take their JointStates serialized (``publish(bytes)``, ``raw=True`` subscriptions):
building a Python message and converting it in rclpy costs more than packing five doubles, on every tick, in both
nodes. Layout (XCDR1, what ROS 2 exchanges): a 4-byte encapsulation header (``00 01``: little endian, ``00 00``:
big endian, then two option bytes), then ``header.stamp`` (int32 sec, uint32 nanosec), ``header.frame_id``, ``name``
(uint32 count, then each string), ``position``, ``velocity``, ``effort`` (uint32 count, then float64 values); a
string is a uint32 length counting its terminating NUL, the UTF-8 bytes and the NUL. Each primitive is aligned to its
size, counted from the end of the encapsulation header; padding bytes are written as zeros and never read.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Sequence

_ENCAPSULATION = {b'\x00\x01': '<', b'\x00\x00': '>'}  # CDR little / big endian
_LE_HEADER = b'\x00\x01\x00\x00'


@dataclass(frozen=True)
class JointStateData:
    """The fields of a JointState: stamp (sec, nanosec), frame_id, names and the three value arrays."""

    sec: int
    nanosec: int
    frame_id: str
    name: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


def _pad(size: int, alignment: int) -> int:
    return -size % alignment


class _Writer:
    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.size = 0  # bytes after the encapsulation header

    def raw(self, data: bytes) -> None:
        self.parts.append(data)
        self.size += len(data)

    def align(self, alignment: int) -> None:
        pad = _pad(self.size, alignment)
        if pad:
            self.raw(b'\x00' * pad)

    def uint32(self, value: int) -> None:
        self.align(4)
        self.raw(struct.pack('<I', value))

    def string(self, text: str) -> None:
        data = text.encode('utf-8') + b'\x00'
        self.uint32(len(data))
        self.raw(data)

    def doubles(self, values: Sequence[float]) -> None:
        self.uint32(len(values))
        if values:
            self.align(8)
            self.raw(struct.pack(f'<{len(values)}d', *values))


def encode_joint_state(*, sec: int, nanosec: int, frame_id: str = '', name: Sequence[str] = (),
                       position: Sequence[float] = (), velocity: Sequence[float] = (),
                       effort: Sequence[float] = ()) -> bytes:
    """The little-endian CDR bytes of a JointState with these fields."""
    writer = _Writer()
    writer.raw(struct.pack('<iI', sec, nanosec))
    writer.string(frame_id)
    writer.uint32(len(name))
    for text in name:
        writer.string(text)
    for values in (position, velocity, effort):
        writer.doubles(values)
    return _LE_HEADER + b''.join(writer.parts)


class JointStateLayout:
    """JointStates whose frame_id, names and array lengths are fixed (a node's own messages): only the stamp and the
    values change, so the bytes between them are laid out once, for encoding and for recognising such a message.

    :param field: the array that carries the values ('position', 'velocity' or 'effort'); the others are empty.
    """

    def __init__(self, *, frame_id: str, name: Sequence[str], field: str, n_values: int) -> None:
        fields = ('position', 'velocity', 'effort')
        if field not in fields:
            raise ValueError(f'field must be one of {fields}, got {field!r}')
        template = encode_joint_state(sec=0, nanosec=0, frame_id=frame_id, name=name, **{field: [0.0] * n_values})
        self.frame_id, self.name, self.field, self.n_values = frame_id, tuple(name), field, n_values
        # the values are the template's last float64 block: only the counts of the empty later arrays follow it
        values_end = len(template) - 4 * (len(fields) - 1 - fields.index(field))
        self._values_start = values_end - 8 * n_values
        self._middle = template[12:self._values_start]
        self._tail = template[values_end:]
        self._size = len(template)
        self._stamp = struct.Struct('<iI')
        self._values = struct.Struct(f'<{n_values}d')

    def encode(self, sec: int, nanosec: int, values: Sequence[float]) -> bytes:
        """The bytes of the message stamped (sec, nanosec) carrying ``values`` (``n_values`` floats)."""
        return b''.join((_LE_HEADER, self._stamp.pack(sec, nanosec), self._middle, self._values.pack(*values),
                         self._tail))

    def decode(self, data: bytes) -> tuple[int, int, tuple[float, ...]] | None:
        """(sec, nanosec, values) of a little-endian message of exactly this layout; None for any other message
        (read it with :func:`decode_joint_state`)."""
        if (len(data) < self._size or data[:2] != _LE_HEADER[:2]
                or data[12:self._values_start] != self._middle or data[self._values_start + 8 * self.n_values:
                                                                    self._size] != self._tail):
            return None
        sec, nanosec = self._stamp.unpack_from(data, 4)
        return sec, nanosec, self._values.unpack_from(data, self._values_start)


def decode_joint_state(data: bytes) -> JointStateData:
    """The fields of the CDR bytes of a JointState.

    :raises ValueError: an unknown encapsulation, a truncated message or an ill-formed string.
    """
    view = memoryview(data)
    endian = _ENCAPSULATION.get(bytes(view[:2]))
    if endian is None:
        raise ValueError(f'not a CDR (XCDR1) message: encapsulation {bytes(view[:4]).hex() or "missing"}')
    body = view[4:]
    offset = 0
    uint32 = struct.Struct(endian + 'I')

    def read_uint32() -> int:
        nonlocal offset
        offset += _pad(offset, 4)
        value, = uint32.unpack_from(body, offset)
        offset += 4
        return value

    def read_string() -> str:
        nonlocal offset
        size = read_uint32()
        if size == 0 or offset + size > len(body) or body[offset + size - 1] != 0:
            raise ValueError('ill-formed string in a JointState')
        text = bytes(body[offset:offset + size - 1]).decode('utf-8')
        offset += size
        return text

    def read_doubles() -> tuple[float, ...]:
        nonlocal offset
        count = read_uint32()
        if not count:
            return ()
        offset += _pad(offset, 8)
        values = struct.unpack_from(f'{endian}{count}d', body, offset)
        offset += 8 * count
        return values

    try:
        sec, nanosec = struct.unpack_from(endian + 'iI', body, 0)
        offset = 8
        frame_id = read_string()
        count = read_uint32()
        if count > len(body):
            raise ValueError(f'a JointState of {len(body)} bytes cannot hold {count} names')
        names = tuple(read_string() for _ in range(count))
        position, velocity, effort = read_doubles(), read_doubles(), read_doubles()
    except struct.error as error:
        raise ValueError(f'truncated JointState ({len(body)} bytes after the header): {error}') from None
    except UnicodeDecodeError as error:
        raise ValueError(f'a JointState string is not UTF-8: {error}') from None
    return JointStateData(sec=sec, nanosec=nanosec, frame_id=frame_id, name=names, position=position,
                          velocity=velocity, effort=effort)


class JointStateReader:
    """:func:`decode_joint_state` that remembers the layout of the last message it read whose values were all in
    ``field``: a message laid out the same (a node's own, encoded by :class:`JointStateLayout`) is read by unpacking
    its stamp and values only."""

    def __init__(self, field: str) -> None:
        self._empty = {name: () for name in ('position', 'velocity', 'effort') if name != field}
        if len(self._empty) != 2:
            raise ValueError(f"field must be 'position', 'velocity' or 'effort', got {field!r}")
        self.field = field
        self._layout: JointStateLayout | None = None

    def __call__(self, data: bytes) -> JointStateData:
        """The fields of ``data``. :raises ValueError: as :func:`decode_joint_state`."""
        layout = self._layout
        if layout is not None:
            known = layout.decode(data)
            if known is not None:
                sec, nanosec, values = known
                return JointStateData(sec=sec, nanosec=nanosec, frame_id=layout.frame_id, name=layout.name,
                                      **{self.field: values}, **self._empty)
        msg = decode_joint_state(data)
        values = getattr(msg, self.field)
        if all(not getattr(msg, name) for name in self._empty) and not (
                layout is not None and (layout.frame_id, layout.name, layout.n_values)
                == (msg.frame_id, msg.name, len(values))):
            self._layout = JointStateLayout(frame_id=msg.frame_id, name=msg.name, field=self.field,
                                            n_values=len(values))
        return msg
