"""MCAP recording of ROS 2 messages (pure: no rclpy) and recovery of killed recordings.

File layout: MCAP profile ``ros2``, schema encoding ``ros2msg`` (the type's .msg text followed by each
dependency once, each preceded by a line of 80 ``=`` and ``MSG: pkg/Type``), message encoding ``cdr``,
zstd-compressed chunks of ``chunk_size`` bytes.

Crash behaviour: the recorder writes straight to the final path, unbuffered at the OS level, one chunk at a time.
A recording whose process was killed has no footer (the usual readers refuse it) but every completed chunk is on
disk; :func:`recover_mcap` copies those into a valid file. What is lost is the chunk in memory: at most 32 KiB, and
no older than the age after which its owner writes a partly filled chunk (:meth:`McapRecorder.flush_older_than`;
``recorder_node``: ``flush_period_s``).

Memory: the writer keeps one chunk index per written chunk for the file's summary (written at ``close``), so a
recorder's memory grows with the number of chunks written (docs/soak.md gives the measured bytes per chunk).
"""
from __future__ import annotations

import os
import re
import struct
import sys
from pathlib import Path
from typing import Iterable, Iterator

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.writer import CompressionType, Writer

SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
PROFILE = 'ros2'
_SEPARATOR = '=' * 80
_PRIMITIVES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring',
})
_STAMP_FIRST_TYPES = ('std_msgs/Header', 'builtin_interfaces/Time')

STATE_TOPIC = '/lander/state'
CONTROL_TOPIC = '/lander/control'
EPISODE_TOPIC = '/lander/episode'
CLOCK_TOPIC = '/clock'


# --------------------------------------------------------------------------------------------- schemas


def _share_dirs() -> list[Path]:
    """Where message packages may live: each AMENT_PREFIX_PATH entry, then this interpreter's prefix."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes += [sys.prefix, sys.base_prefix]
    seen: list[Path] = []
    for prefix in prefixes:
        share = Path(prefix) / 'share'
        if share not in seen:
            seen.append(share)
    return seen


def _normalise_type_name(name: str) -> str:
    """'sensor_msgs/msg/JointState' or 'sensor_msgs/JointState' -> 'sensor_msgs/JointState'."""
    parts = name.strip().split('/')
    if len(parts) == 3 and parts[1] == 'msg':
        return f'{parts[0]}/{parts[2]}'
    if len(parts) == 2:
        return name.strip()
    raise ValueError(f'not a message type name: {name!r} (expected pkg/msg/Type or pkg/Type)')


def _msg_path(type_name: str, share_dirs: Iterable[Path]) -> Path:
    package, message = type_name.split('/')
    for share in share_dirs:
        candidate = share / package / 'msg' / f'{message}.msg'
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f'no definition of {type_name} (looked for {package}/msg/{message}.msg under share/)')


def _field_types(text: str, package: str) -> list[str]:
    """The complex (non-primitive) field types of a .msg text, in order, as 'pkg/Type'."""
    types = []
    for raw_line in text.splitlines():
        line = raw_line.split('#', 1)[0].strip()
        if not line:
            continue
        field_type = line.split()[0]  # constants and defaults have primitive types: skipped below
        base = re.sub(r'\[.*\]$', '', field_type)
        base = re.sub(r'<=\d+$', '', base)
        if base in _PRIMITIVES:
            continue
        if base == 'Header':
            base = 'std_msgs/Header'
        elif '/' not in base:
            base = f'{package}/{base}'
        types.append(_normalise_type_name(base))
    return types


def ros2msg_schema(msg_type_name: str, *, share_dirs: Iterable[Path] | None = None) -> str:
    """The ``ros2msg`` schema text of ``msg_type_name`` (e.g. 'sensor_msgs/msg/JointState') from the .msg files.

    :param msg_type_name: 'pkg/msg/Type' or 'pkg/Type'.
    :param share_dirs: folders holding ``<pkg>/msg/<Type>.msg``; default: AMENT_PREFIX_PATH entries and the
        interpreter's prefix, each + '/share'.
    :raises FileNotFoundError: a definition is missing.
    """
    dirs = list(share_dirs) if share_dirs is not None else _share_dirs()
    root = _normalise_type_name(msg_type_name)
    texts: dict[str, str] = {}
    order: list[str] = []

    def visit(type_name: str) -> None:
        if type_name in texts:
            return
        text = _msg_path(type_name, dirs).read_text(encoding='utf-8')
        texts[type_name] = text
        order.append(type_name)
        for dependency in _field_types(text, type_name.split('/')[0]):
            visit(dependency)

    visit(root)
    parts = [texts[root].rstrip('\n')]
    for type_name in order[1:]:
        parts.append(f'{_SEPARATOR}\nMSG: {type_name}\n{texts[type_name].rstrip(chr(10))}')
    return '\n'.join(parts) + '\n'


def schema_starts_with_stamp(schema_text: str) -> bool:
    """True when the message's first field is a std_msgs/Header or a builtin_interfaces/Time."""
    for raw_line in schema_text.splitlines():
        line = raw_line.split('#', 1)[0].strip()
        if not line:
            continue
        if line.startswith(_SEPARATOR):
            return False
        field_type = line.split()[0]
        if field_type == 'Header':
            return True
        try:
            return _normalise_type_name(field_type) in _STAMP_FIRST_TYPES
        except ValueError:
            return False
    return False


def stamp_ns_from_cdr(data: bytes) -> int | None:
    """The leading builtin_interfaces/Time (sec, nanosec) of a CDR message as integer ns, None if too short.

    Valid for messages whose first field is a Header or a Time (see :func:`schema_starts_with_stamp`).
    """
    if len(data) < 12:
        return None
    endian = '<' if data[1] & 0x01 else '>'
    sec, nanosec = struct.unpack_from(f'{endian}iI', data, 4)
    return sec * 1_000_000_000 + nanosec


# --------------------------------------------------------------------------------------------- writer


class _UnbufferedFile:
    """A write-only file whose every write reaches the OS at once (completed chunks survive a SIGKILL).

    Not an ``io.RawIOBase``, so that the MCAP writer uses it as is instead of wrapping it in a buffer.
    """

    def __init__(self, path: Path) -> None:
        self._raw = open(path, 'wb', buffering=0)  # noqa: SIM115 (closed in close())
        self._position = 0

    def write(self, data) -> int:
        view = memoryview(data)
        written = 0
        while written < len(view):
            written += self._raw.write(view[written:])
        self._position += written
        return written

    def tell(self) -> int:
        return self._position

    def flush(self) -> None:
        pass

    def writable(self) -> bool:
        return True

    def close(self) -> None:
        if not self._raw.closed:
            self._raw.close()


class McapRecorder:
    """Writes pre-serialized (CDR) ROS 2 messages to an MCAP file.

    ``register`` a topic once with its type and schema, then ``write`` its messages; ``close`` (safe twice, also by
    leaving a ``with`` block) writes the summary and footer. The file is written in place (see the module docstring).

    :param path: output file; its folder must exist.
    :param chunk_size: chunk size [bytes]; smaller chunks lose less on a crash.
    """

    def __init__(self, path: str | os.PathLike, *, chunk_size: int = 32 * 1024) -> None:
        if chunk_size <= 0:
            raise ValueError(f'chunk_size must be > 0 bytes, got {chunk_size}')
        self.path = Path(path)
        self._file = _UnbufferedFile(self.path)
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library='lander_guidance recorder')
        self._schema_ids: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequences: dict[str, int] = {}
        self._closed = False
        self.message_count = 0
        self.pending_since_ns: int | None = None  # log time of the oldest message not yet in a written chunk

    def register(self, topic: str, msg_type_name: str, schema_text: str | None = None) -> None:
        """Declare ``topic`` with type ``msg_type_name`` ('pkg/msg/Type'); schema from the .msg files if None."""
        if topic in self._channels:
            raise ValueError(f'topic {topic} already registered')
        type_name = msg_type_name.strip()
        if schema_text is None:
            schema_text = ros2msg_schema(type_name)
        key = f'{type_name}\0{schema_text}'
        if key not in self._schema_ids:
            self._schema_ids[key] = self._writer.register_schema(
                name=type_name, encoding=SCHEMA_ENCODING, data=schema_text.encode('utf-8'))
        self._channels[topic] = self._writer.register_channel(
            topic=topic, message_encoding=MESSAGE_ENCODING, schema_id=self._schema_ids[key])
        self._sequences[topic] = 0

    def is_registered(self, topic: str) -> bool:
        return topic in self._channels

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        """Append one serialized message of a registered ``topic``; times are integer ns."""
        if self._closed:
            raise ValueError(f'recorder of {self.path} is closed')
        try:
            channel_id = self._channels[topic]
        except KeyError:
            raise ValueError(f'topic {topic} not registered') from None
        written = self._file.tell()
        self._writer.add_message(channel_id=channel_id, log_time=int(log_time_ns), data=bytes(data),
                                 publish_time=int(publish_time_ns), sequence=self._sequences[topic])
        self._sequences[topic] += 1
        self.message_count += 1
        if self._file.tell() != written:  # the chunk filled up and was written, this message with it
            self.pending_since_ns = None
        elif self.pending_since_ns is None:
            self.pending_since_ns = int(log_time_ns)

    def flush_older_than(self, *, age_ns: int, now_ns: int) -> bool:
        """Write the chunk in progress when its oldest message was logged ``age_ns`` or more before ``now_ns``
        (ns, the log-time clock), so that a kill loses no message older than that; whether it wrote one."""
        if self._closed or self.pending_since_ns is None or now_ns - self.pending_since_ns < age_ns:
            return False
        self._writer.flush()
        self.pending_since_ns = None
        return True

    def close(self) -> None:
        """Write the last chunk, summary and footer; a second call does nothing."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


# --------------------------------------------------------------------------------------------- recovery


def _iter_completed(src: Path) -> Iterator[tuple]:
    """(schema, channel, message) of every completed record of a possibly truncated file, in file order."""
    with open(src, 'rb') as stream:
        reader = NonSeekingReader(stream)
        iterator = reader.iter_messages(log_time_order=False)
        while True:
            try:
                item = next(iterator)
            except StopIteration:
                return
            except (McapError, EOFError, struct.error, ValueError):
                return  # the truncated tail: the chunk being written when the process died
            yield item


def recover_mcap(src: str | os.PathLike, dst: str | os.PathLike) -> int:
    """Copy the messages of every completed chunk of ``src`` (e.g. a killed recording) into a valid file ``dst``.

    :returns: the number of messages copied.
    """
    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve():
        raise ValueError('recover_mcap needs distinct source and destination files')
    count = 0
    with McapRecorder(dst) as recorder:
        for schema, channel, message in _iter_completed(src):
            if not recorder.is_registered(channel.topic):
                recorder.register(channel.topic, schema.name if schema else '',
                                  schema.data.decode('utf-8') if schema else '')
            recorder.write(channel.topic, message.data, message.log_time, message.publish_time)
            count += 1
    return count
