"""A recording of bounded files: the MCAP closed and the next part started every so long.

An MCAP writer keeps one chunk index per chunk written, for the summary it writes at the close (about 0.5 KiB
each, docs/soak.md): a single file's writer grows for as long as the recording runs. ``SplitRecorder`` closes
its file, summary and all, once the first message of the file is ``split_after_ns`` of log time old, and goes on
in the next part, so that what it keeps is bounded by one part's chunks.

The parts of a recording ``landing.mcap`` are ``landing.mcap`` itself, then ``landing.part001.mcap``,
``landing.part002.mcap``, ...: a recording short enough for one part is the one file it always was, and
``recording_parts`` lists them in order (``read_run`` reads them as one run). Every part is a complete MCAP file
with its own schemas and channels.
"""
from __future__ import annotations

import os
from pathlib import Path

from lander_guidance.nodes.recorder import McapRecorder

PART_SUFFIX = '.part{index:03d}'


def part_path(path: str | os.PathLike, index: int) -> Path:
    """Part ``index`` of the recording ``path`` (0: ``path`` itself)."""
    path = Path(path)
    if index < 0:
        raise ValueError(f'part index must be >= 0, got {index}')
    if index == 0:
        return path
    return path.with_name(path.stem + PART_SUFFIX.format(index=index) + path.suffix)


def recording_parts(path: str | os.PathLike) -> list[Path]:
    """The files of the recording ``path``, in order: ``path``, then every following part up to the first that
    is missing."""
    parts = [Path(path)]
    while part_path(path, len(parts)).exists():
        parts.append(part_path(path, len(parts)))
    return parts


def remove_later_parts(path: str | os.PathLike) -> list[Path]:
    """Delete the parts after the first of an earlier recording to ``path`` (a new recording there overwrites its
    first part: the rest would be read as this one's); the paths removed."""
    removed = recording_parts(path)[1:]
    for part in removed:
        part.unlink()
    return removed


class SplitRecorder:
    """``McapRecorder``'s interface over a recording of parts (module docstring).

    :param path: the recording (its first part); its folder must exist.
    :param chunk_size: chunk size [bytes] of each part.
    :param split_after_ns: log time [ns] after a part's first message at which the next message starts a new part
        (0: never; one file, as ``McapRecorder``).
    """

    def __init__(self, path: str | os.PathLike, *, chunk_size: int, split_after_ns: int = 0) -> None:
        if split_after_ns < 0:
            raise ValueError(f'split_after_ns must be >= 0 (0: one file), got {split_after_ns}')
        self.path = Path(path)
        self.chunk_size = chunk_size
        self.split_after_ns = int(split_after_ns)
        self.stale_parts = remove_later_parts(self.path)
        self._topics: dict[str, tuple[str, str | None]] = {}
        self._part = McapRecorder(self.path, chunk_size=chunk_size)
        self.parts = [self.path]
        self._part_started_ns: int | None = None
        self._written_before = 0  # messages of the parts already closed

    @property
    def message_count(self) -> int:
        """Messages written to every part."""
        return self._written_before + self._part.message_count

    @property
    def pending_since_ns(self) -> int | None:
        return self._part.pending_since_ns

    @property
    def current(self) -> McapRecorder:
        """The part being written."""
        return self._part

    def register(self, topic: str, msg_type_name: str, schema_text: str | None = None) -> None:
        """Declare ``topic`` (``McapRecorder.register``); every later part declares it too."""
        self._part.register(topic, msg_type_name, schema_text)
        self._topics[topic] = (msg_type_name, schema_text)

    def is_registered(self, topic: str) -> bool:
        return topic in self._topics

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        """Append one serialized message; a message ``split_after_ns`` or more after the part's first one
        starts the next part."""
        if (self.split_after_ns and self._part_started_ns is not None
                and log_time_ns - self._part_started_ns >= self.split_after_ns):
            self._next_part()
        self._part.write(topic, data, log_time_ns, publish_time_ns)
        if self._part_started_ns is None:
            self._part_started_ns = int(log_time_ns)

    def _next_part(self) -> None:
        self._written_before += self._part.message_count
        self._part.close()
        path = part_path(self.path, len(self.parts))
        self._part = McapRecorder(path, chunk_size=self.chunk_size)
        for topic, (type_name, schema_text) in self._topics.items():
            self._part.register(topic, type_name, schema_text)
        self.parts.append(path)
        self._part_started_ns = None

    def flush_older_than(self, *, age_ns: int, now_ns: int) -> bool:
        """``McapRecorder.flush_older_than`` on the part being written."""
        return self._part.flush_older_than(age_ns=age_ns, now_ns=now_ns)

    def close(self) -> None:
        """Close the part being written (safe twice)."""
        self._part.close()

    def __enter__(self) -> SplitRecorder:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()
