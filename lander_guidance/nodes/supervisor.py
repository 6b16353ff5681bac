"""Start the recorder, the policy and the simulator as processes, run one landing, return the recording.

Each node is ``python -m <module> --ros-args --params-file config/<problem>.yaml -p name:=value ...``: the
problem's parameter file holds the set-up of the three nodes, the ``-p`` after it the run's own values (initial
state, clock mode, model, output). Each runs with ``ROS_DOMAIN_ID`` (a free one is chosen and held with a lock
file when none is given) and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``. The simulator
waits (matched subscription counts) until the policy and the recorder are connected, runs the landing and exits;
the others are then stopped with SIGINT. Each process writes its log to ``out_dir/<node>.log``.
"""
from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Sequence

from lander_guidance.share import SOURCE_ROOT, params_file  # SOURCE_ROOT: the children import from it

DOMAIN_RANGE = range(1, 102)  # ROS_DOMAIN_ID values used for automatic choices
STOP_TIMEOUT_S = 10.0  # wall time [s] a node gets to exit after SIGINT before it is killed
LOG_TAIL_CHARS = 3000
RECORDING_NAME = 'landing.mcap'
_LOCK_DIR = Path(tempfile.gettempdir()) / 'lander_guidance_domains'


@contextmanager
def reserve_domain_id(domain_id: int | None) -> Iterator[int]:
    """``domain_id``, or a free one held (lock file) for the duration of the block."""
    if domain_id is not None:
        if not 0 <= domain_id <= 232:
            raise ValueError(f'ROS_DOMAIN_ID must be in 0..232, got {domain_id}')
        yield domain_id
        return
    _LOCK_DIR.mkdir(parents=True, exist_ok=True)
    start = os.getpid() % len(DOMAIN_RANGE)
    for i in range(len(DOMAIN_RANGE)):
        candidate = DOMAIN_RANGE[(start + i) % len(DOMAIN_RANGE)]
        handle = open(_LOCK_DIR / f'{candidate}.lock', 'w')  # noqa: SIM115 (held until the block ends)
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        try:
            yield candidate
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
            handle.close()
        return
    raise RuntimeError(f'no free ROS_DOMAIN_ID in {DOMAIN_RANGE.start}..{DOMAIN_RANGE.stop - 1}')


def _ros_value(value) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(_ros_value(v) for v in value) + ']'
    if isinstance(value, float):
        return repr(value)
    return str(value)


def node_command(module: str, parameters: dict, *, parameter_file: Path | None = None,
                 remaps: dict[str, str] | None = None) -> list[str]:
    """``[python, -m, module, --ros-args, --params-file, FILE, -p, k:=v, ..., -r from:=to, ...]``: a ``-p``
    after the file overrides the file's value (the last assignment wins); ``remaps``: topic remappings."""
    command = [sys.executable, '-m', module, '--ros-args']
    if parameter_file is not None:
        command += ['--params-file', str(parameter_file)]
    for key, value in parameters.items():
        command += ['-p', f'{key}:={_ros_value(value)}']
    for old, new in (remaps or {}).items():
        command += ['-r', f'{old}:={new}']
    return command


def log_tail(path: Path, chars: int = LOG_TAIL_CHARS) -> str:
    try:
        text = path.read_text(errors='replace')
    except OSError:
        return '(no log)'
    return text[-chars:]


def node_env(domain_id: int) -> dict:
    """The environment of a node process: this one's, on ``domain_id``, discovery on this host, the source tree
    importable."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env['PYTHONPATH'] = os.pathsep.join(p for p in (str(SOURCE_ROOT), env.get('PYTHONPATH', '')) if p)
    return env


def stop_process(process: subprocess.Popen, timeout_s: float = STOP_TIMEOUT_S) -> int:
    """SIGINT, wait up to ``timeout_s`` [s], then SIGKILL; returns the exit status."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            return process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            process.kill()
    return process.wait()


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the main thread is, as an interrupt (``interrupt_on_sigterm``)."""


def _raise_terminated(signum, frame) -> None:
    raise Terminated(f'signal {signum}')


@contextmanager
def interrupt_on_sigterm() -> Iterator[None]:
    """Within the block a SIGTERM raises ``Terminated`` (a KeyboardInterrupt) in the main thread, so that the
    ``finally`` blocks that stop the nodes run, as on Ctrl-C: Python's default for SIGTERM ends the process at once
    and leaves its nodes running. Outside the main thread (where no handler can be set) it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_landing(*, problem: str, initial_state: Sequence[float], out_dir: Path, model_dir: Path | None = None,
                domain_id: int | None = None, clock_mode: str = 'lockstep', timeout_s: float = 120.0,
                sim_parameters: dict | None = None, law: str = 'dnn',
                guidance_parameters: dict | None = None) -> Path:
    """Run one landing with the three nodes and return the recording ``out_dir/landing.mcap``.

    :param problem: problem name, e.g. 'quad-qc'.
    :param initial_state: x_0 in SI units (model state order).
    :param out_dir: folder for the recording and the logs (created).
    :param model_dir: policy model directory; None = the shipped model of ``problem``.
    :param domain_id: ROS_DOMAIN_ID; None = a free one in 1..101.
    :param clock_mode: 'lockstep' or 'realtime'.
    :param timeout_s: wall-time limit [s] of the whole run.
    :param sim_parameters: extra sim_node parameters (e.g. {'time_limit_s': 10.0}).
    :param law: the guidance node's law ('dnn', 'zem-zev', 'mpc', 'convex'; ``lander_guidance.baselines.laws``).
    :param guidance_parameters: extra dnn_node parameters (e.g. {'thrust_margin': 0.03}).
    :raises ValueError: ``problem`` has no parameter file (``config/<problem>.yaml``).
    :raises RuntimeError: a node died or failed, or the run took longer than ``timeout_s`` (with log tails).
    """
    parameter_file = params_file(problem)
    if not parameter_file.is_file():
        raise ValueError(f'no parameter file for problem {problem!r}: {parameter_file}')
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    recording = out_dir / RECORDING_NAME
    recording.unlink(missing_ok=True)
    # the file connects the three nodes (the controller takes states once the simulator and the recorder read
    # its controls; the simulator starts once both read its states); these are the run's own values
    dnn_parameters = {'trigger': 'state' if clock_mode == 'lockstep' else 'timer', 'law': law,
                      **(guidance_parameters or {})}
    if model_dir is not None:
        dnn_parameters['model_dir'] = str(Path(model_dir).resolve())
    sim = {'initial_state': [float(v) for v in initial_state], 'clock_mode': clock_mode,
           'startup_timeout_s': max(1.0, min(30.0, timeout_s)), **(sim_parameters or {})}
    nodes = {
        'recorder_node': ('lander_guidance.nodes.recorder_node', {'output': str(recording.resolve())}),
        'dnn_node': ('lander_guidance.nodes.dnn_node', dnn_parameters),
        'sim_node': ('lander_sim.sim_node', sim),
    }
    with reserve_domain_id(domain_id) as domain:
        env = node_env(domain)
        processes: dict[str, subprocess.Popen] = {}
        logs = {name: out_dir / f'{name}.log' for name in nodes}
        try:
            for name, (module, parameters) in nodes.items():
                with open(logs[name], 'wb') as log:
                    command = node_command(module, parameters, parameter_file=parameter_file)
                    processes[name] = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=env)
            deadline = time.monotonic() + timeout_s
            while processes['sim_node'].poll() is None:
                for name in ('recorder_node', 'dnn_node'):
                    code = processes[name].poll()
                    if code is not None:
                        raise RuntimeError(f'{name} exited early with status {code}:\n{log_tail(logs[name])}')
                if time.monotonic() > deadline:
                    raise RuntimeError(f'landing not over after {timeout_s:g} s; sim_node log:\n'
                                       f'{log_tail(logs["sim_node"])}')
                time.sleep(0.05)
            sim_code = processes['sim_node'].returncode
            if sim_code != 0:
                raise RuntimeError(f'sim_node exited with status {sim_code}:\n{log_tail(logs["sim_node"])}')
            for name in ('dnn_node', 'recorder_node'):
                code = stop_process(processes[name])
                if name == 'recorder_node' and code != 0:
                    raise RuntimeError(f'recorder_node exited with status {code}:\n{log_tail(logs[name])}')
        finally:  # the simulator first, the recorder last, each by SIGINT (the recorder closes its file)
            for process in reversed(list(processes.values())):
                if process.poll() is None:
                    stop_process(process)
    if not recording.is_file():
        raise RuntimeError(f'no recording at {recording}:\n{log_tail(logs["recorder_node"])}')
    return recording
