"""Read-back of a recorded landing run as numpy arrays (the recording's own topics and messages)."""
from __future__ import annotations

import json
import os
import struct
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError

from lander_guidance.nodes.recorder import CONTROL_TOPIC, EPISODE_TOPIC, STATE_TOPIC, recover_mcap
from lander_guidance.nodes.recording_parts import recording_parts



@dataclass(frozen=True, kw_only=True)
class RunRecord:
    """One recorded landing run, as numpy arrays.

    ``state_times`` [s] (simulated time, header stamps), ``states`` (K, n_state) SI, ``state_names``;
    ``control_times`` [s] (stamp of the state each control answers), ``controls`` (M, n_control);
    A state sent again with the stamp of the one before it is read once.
    ``episode``: the parsed /lander/episode JSON of the last landing ({} if none was recorded); ``episodes``: all
    of them, in order (a campaign's, one per landing); ``recovered``: the file was truncated.
    """

    state_times: np.ndarray
    states: np.ndarray
    state_names: tuple[str, ...]
    control_times: np.ndarray
    controls: np.ndarray
    control_names: tuple[str, ...]
    episode: dict = field(default_factory=dict)
    episodes: tuple[dict, ...] = ()
    recovered: bool = False


def _stamp_s(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def _decode_run(paths: list[Path], *, recovered: bool) -> RunRecord:
    from mcap_ros2.reader import read_ros2_messages

    state_t, states, control_t, controls = [], [], [], []
    state_names: tuple[str, ...] = ()
    control_names: tuple[str, ...] = ()
    episodes: list[dict] = []
    topics = [STATE_TOPIC, CONTROL_TOPIC, EPISODE_TOPIC]
    items = (item for path in paths for item in read_ros2_messages(str(path), topics=topics))
    for item in items:
        msg = item.ros_msg
        topic = item.channel.topic
        if topic == STATE_TOPIC:
            if state_t and _stamp_s(msg) == state_t[-1]:
                continue  # the same tick's state sent again (a lockstep simulator waiting for its control)
            state_t.append(_stamp_s(msg))
            states.append(list(msg.position))
            state_names = state_names or tuple(msg.name)
        elif topic == CONTROL_TOPIC:
            control_t.append(_stamp_s(msg))
            controls.append(list(msg.effort))
            control_names = control_names or tuple(msg.name)
        else:
            try:
                episodes.append(json.loads(msg.data))
            except json.JSONDecodeError:
                episodes.append({'raw': msg.data})
    n_state = len(states[0]) if states else len(state_names)
    n_control = len(controls[0]) if controls else 2
    return RunRecord(
        state_times=np.asarray(state_t, dtype=float),
        states=np.asarray(states, dtype=float).reshape(len(states), n_state),  # no state: (0, 0)
        state_names=state_names,
        control_times=np.asarray(control_t, dtype=float),
        controls=np.asarray(controls, dtype=float).reshape(len(controls), n_control),
        control_names=control_names,
        episode=episodes[-1] if episodes else {},
        episodes=tuple(episodes),
        recovered=recovered,
    )


def read_run(path: str | os.PathLike) -> RunRecord:
    """Read a recorded run (states, controls, episode), every part of it in order (``recording_parts``: a
    recording split by the recorder's ``split_after_s``); a truncated part is read through :func:`recover_mcap`."""
    parts = recording_parts(path)
    try:
        return _decode_run(parts, recovered=False)
    except (McapError, EOFError, struct.error):
        pass
    with tempfile.TemporaryDirectory() as tmp:
        readable, recovered = [], False
        for index, part in enumerate(parts):
            try:
                _decode_run([part], recovered=False)
                readable.append(part)
            except (McapError, EOFError, struct.error):
                repaired = Path(tmp) / f'recovered{index}.mcap'
                recover_mcap(part, repaired)
                readable.append(repaired)
                recovered = True
        return _decode_run(readable, recovered=recovered)


def split_landings(record: RunRecord) -> list[RunRecord]:
    """The landings of a campaign recording, each with its own times from 0 [s]: landing i holds the states and
    controls stamped start_t_i ... start_t_i + ticks_i / control_rate_hz (its /lander/episode message).
    ValueError when an episode message lacks them or a landing's states are not all there."""
    landings = []
    for episode in record.episodes:
        if not all(key in episode for key in ('start_t', 'ticks', 'control_rate_hz')):
            raise ValueError(f'episode message without start_t, ticks and control_rate_hz: {episode}')
        rate_hz, ticks = float(episode['control_rate_hz']), int(episode['ticks'])
        tolerance = 0.25 / rate_hz
        start = float(episode['start_t'])
        end = start + ticks / rate_hz
        states = (record.state_times > start - tolerance) & (record.state_times < end + tolerance)
        controls = (record.control_times > start - tolerance) & (record.control_times < end + tolerance)
        if int(states.sum()) != ticks + 1:
            raise ValueError(f'landing {episode.get("episode")}: {int(states.sum())} states recorded, '
                             f'{ticks + 1} published')
        landings.append(RunRecord(
            state_times=record.state_times[states] - start, states=record.states[states],
            state_names=record.state_names, control_times=record.control_times[controls] - start,
            controls=record.controls[controls], control_names=record.control_names, episode=episode,
            episodes=(episode,), recovered=record.recovered))
    return landings
