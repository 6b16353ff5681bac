"""Faults through real processes: garbage on /lander/state, and SIGKILLed nodes (guidance, recorder, simulator) in
lockstep and realtime. Each test states what the vehicle sees: which control is held, and for how long."""
from __future__ import annotations

import contextlib
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from lander_guidance.evaluation.closed_loop import fly
from lander_guidance.learning.policy import load_policy
from lander_guidance.nodes.guidance_checks import check_state
from lander_guidance.nodes.recorder import recover_mcap
from lander_guidance.nodes.run_record import read_run
from lander_guidance.nodes.supervisor import node_command, reserve_domain_id
from lander_guidance.share import params_file
from lander_sim.joint_state_cdr import JointStateReader, encode_joint_state
from lander_sim.problems import get_problem
from ros_helpers import ROOT, policy_probe, ros_env, spin_for, start_module, write_pd_model, write_random_model

MODEL = get_problem('quad-qc').model
NAMES = tuple(MODEL.state_names)
X0 = [2.0, 10.0, 0.0, 0.0, 0.0]
N_MALFORMED = 2000
VALID_EVERY = 100  # one well-formed state among each 100 messages, each answered


@pytest.fixture
def domain_id():
    with reserve_domain_id(None) as domain:
        yield domain


def malformed_states(n: int, *, seed: int) -> list[bytes]:
    """``n`` serialized messages that dnn_node must refuse: wrong sizes, NaN/inf values, wrong names, random
    bytes and valid messages cut short, in a seeded mix."""
    rng = np.random.default_rng(seed)
    messages = []
    for i in range(n):
        kind = i % 5
        stamp = dict(sec=10_000 + i, nanosec=0, frame_id='landing_site')
        if kind == 0:
            size = int(rng.choice([0, 1, 2, 3, 4, 6, 7, 50]))
            messages.append(encode_joint_state(**stamp, name=NAMES[:min(size, 5)], position=rng.normal(size=size).tolist()))
        elif kind == 1:
            x = rng.normal(size=5)
            x[rng.integers(5)] = rng.choice([np.nan, np.inf, -np.inf])
            messages.append(encode_joint_state(**stamp, name=NAMES, position=x.tolist()))
        elif kind == 2:
            names = [''.join(rng.choice(list('abcxyz'), size=rng.integers(1, 4))) for _ in range(5)]
            names[0] = 'X'  # never all equal to the model's
            messages.append(encode_joint_state(**stamp, name=names, position=rng.normal(size=5).tolist()))
        elif kind == 3:
            messages.append(rng.bytes(int(rng.integers(0, 200))))
        else:
            whole = encode_joint_state(**stamp, name=NAMES, position=rng.normal(size=5).tolist())
            # cut 9 bytes short at least: the link pads a payload with up to 3 zeros to a multiple of 4 bytes,
            # which would restore a message cut inside its last two (zero) array counts
            messages.append(whole[:int(rng.integers(0, len(whole) - 8))])
    return messages


def test_two_thousand_malformed_states_and_random_bytes_never_take_dnn_node_down(tmp_path, domain_id):
    """2,000 malformed messages (each one refused by check_state here first, as sent and as padded by the link),
    with a valid state after each 100:
    dnn_node stays up, answers exactly the 20 valid states, and never publishes a non-finite control."""
    messages = malformed_states(N_MALFORMED, seed=15)
    reader = JointStateReader('position')
    padded = [m + b'\x00' * (-len(m) % 4) for m in messages]  # as the link may deliver them
    reader(encode_joint_state(sec=0, nanosec=0, frame_id='landing_site', name=NAMES, position=X0))  # as dnn_node's
    assert not any(check_state(m, read=reader, state_names=NAMES).ok for m in messages + padded)
    model_dir = write_random_model(tmp_path / 'model')
    log = tmp_path / 'dnn_node.log'
    dnn = start_module('lander_guidance.nodes.dnn_node', {'model_dir': str(model_dir), 'trigger': 'state'},
                       domain_id=domain_id, log=log)
    valid_stamps = []
    try:
        with policy_probe(domain_id=domain_id, name='fuzz_probe') as (pub, executor, arrivals):
            assert dnn.poll() is None, log.read_text()
            for i, data in enumerate(messages):
                pub.publish(data)
                if (i + 1) % VALID_EVERY == 0:
                    valid_stamps.append(i + 1)
                    pub.publish(encode_joint_state(sec=i + 1, nanosec=0, frame_id='landing_site', name=NAMES,
                                                   position=X0))
                    spin_for(executor, 0.05)  # paced: no history of the reliable link ever overflows
            spin_for(executor, 20.0, until=lambda: len(arrivals) >= len(valid_stamps))
            spin_for(executor, 0.5)
            assert dnn.poll() is None, log.read_text()[-3000:]
    finally:
        dnn.send_signal(signal.SIGINT)
        code = dnn.wait(timeout=20)
    controls = [m for _, m in arrivals]
    assert [m.header.stamp.sec for m in controls] == valid_stamps
    assert all(np.all(np.isfinite(m.effort)) and len(m.effort) == 2 for m in controls)
    np.testing.assert_allclose(controls[-1].effort, load_policy(model_dir)(np.array(X0)))
    text = log.read_text()
    assert code == 0, text[-3000:]
    assert 'rejecting state' in text and 'callback failed' not in text


# ------------------------------------------------------------------------------------------------ killed processes

DNN = 'lander_guidance.nodes.dnn_node'
SIM = 'lander_sim.sim_node'
RECORDER = 'lander_guidance.nodes.recorder_node'
RATE_HZ = 100.0
KILL_AT_S = 3.0  # realtime: simulated time [s] at which the controller is killed


class Nodes:
    """Node processes of one test, started as ``lander run`` starts them (the problem's parameter file, then the
    test's own values), each with its own log; ``close()`` ends those still running.

    ``udp_only``: Fast DDS over UDP alone (``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``). Over the default shared-memory
    transport a SIGKILLed reader stalls its writers for about 2 s (docs/faults.md), which would stop a realtime
    simulator's clock for that long: the realtime tests fly on UDP, as a realtime run with faults should.
    """

    def __init__(self, tmp_path: Path, domain_id: int, *, udp_only: bool = False) -> None:
        self.tmp_path, self.domain_id = tmp_path, domain_id
        self.env = ros_env(domain_id)
        if udp_only:
            self.env['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'
        self.processes: list[tuple[str, subprocess.Popen]] = []

    def start(self, name: str, module: str, parameters: dict) -> subprocess.Popen:
        if module == SIM:  # its three readers: the controller, the recorder and the test's watch
            parameters = {'min_state_subscribers': 3, **parameters}
        log = self.tmp_path / f'{name}.log'
        with open(log, 'wb') as out:
            process = subprocess.Popen(node_command(module, parameters, parameter_file=params_file('quad-qc')),
                                       stdout=out, stderr=subprocess.STDOUT, env=self.env, cwd=ROOT)
        self.processes.append((name, process))
        return process

    def log(self, name: str) -> str:
        return (self.tmp_path / f'{name}.log').read_text(errors='replace')

    def kill(self, process: subprocess.Popen) -> float:
        """SIGKILL; returns the wall time [s since the epoch] of the kill."""
        killed_at = time.time()
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=10)
        return killed_at

    def close(self) -> None:
        for _, process in self.processes:
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
        for _, process in self.processes:
            try:
                process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


class Watch:
    """A node in the test process that reads /lander/state (serialized: light enough to keep up): the latest
    simulated time [s]."""

    def __init__(self, domain_id: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node('fault_watch', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.t_sim = -1.0
        self._read = JointStateReader('position')
        self.node.create_subscription(JointState, '/lander/state', self._on_state, qos, raw=True)

    def _on_state(self, data: bytes) -> None:
        msg = self._read(data)
        self.t_sim = msg.sec + 1e-9 * msg.nanosec

    def spin_until(self, done, *, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not done():
            if time.monotonic() > deadline:
                raise AssertionError(f'not within {timeout_s:g} s: {what}')
            self.executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        import rclpy
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@contextlib.contextmanager
def _nodes_and_watch(tmp_path: Path, domain_id: int, *, udp_only: bool):
    started = Nodes(tmp_path, domain_id, udp_only=udp_only)
    watch = Watch(domain_id)
    try:
        yield started, watch
    finally:
        watch.close()
        started.close()


@pytest.fixture
def nodes(tmp_path, domain_id):
    with _nodes_and_watch(tmp_path, domain_id, udp_only=False) as pair:
        yield pair


@pytest.fixture
def udp_nodes(tmp_path, domain_id):
    with _nodes_and_watch(tmp_path, domain_id, udp_only=True) as pair:
        yield pair


@pytest.mark.parametrize('dispersed', [False, True], ids=['nominal', 'dispersed'])
def test_lockstep_dnn_node_killed_and_restarted_the_simulator_waits_and_the_landing_is_unchanged(tmp_path, nodes,
                                                                                                  dispersed):
    """Lockstep, control_timeout_action 'wait': with the controller SIGKILLed at t >= 1 s and restarted, simulated
    time stands still while no controller answers (its state is sent again each control_timeout_s), so the vehicle
    never flies on a held control: the recorded landing is the uninterrupted one (the offline loop's, to 1e-12).
    Dispersed (the shipped quad-qc network under the default set, seed 4): every re-sent state is the same
    observation (the noise is a function of the tick), so the restarted controller answers what the offline twin
    saw, and the true landing is the twin's."""
    from lander_guidance.learning.policy import default_model_dir
    from lander_sim.dispersions import default_dispersions, landing_seed

    started, watch = nodes
    problem = get_problem('quad-qc')
    model_dir = default_model_dir('quad-qc') if dispersed else write_pd_model(tmp_path / 'model')
    dispersion = {'dispersions': 'default', 'dispersion_seed': 4} if dispersed else {}
    recording = tmp_path / 'landing.mcap'
    started.start('recorder', RECORDER, {'output': str(recording)})
    dnn = started.start('dnn_1', DNN, {'model_dir': str(model_dir)})
    sim = started.start('sim', SIM, {'initial_state': X0, 'control_timeout_s': 0.5, **dispersion})
    watch.spin_until(lambda: watch.t_sim >= 1.0, timeout_s=60, what='the landing reaching t = 1 s')
    started.kill(dnn)
    t_kill = watch.t_sim
    time.sleep(1.5)  # three control timeouts without a controller
    watch.spin_until(lambda: True, timeout_s=1, what='')
    assert watch.t_sim == t_kill and sim.poll() is None  # simulated time stands still
    started.start('dnn_2', DNN, {'model_dir': str(model_dir)})
    assert sim.wait(timeout=90) == 0, started.log('sim')
    started.close()
    run = read_run(recording)
    twin = dict(dispersions=default_dispersions(problem), dispersion_seed=landing_seed(4, 0)) if dispersed else {}
    offline = fly(problem=problem, policy=load_policy(model_dir), initial_state=np.array(X0), **twin)
    episode = run.episode
    assert episode['reason'] == offline.end_reason == 'target'
    assert episode['state_resends'] >= 2 and episode['longest_hold_s'] == 0.0
    assert 1.0 <= t_kill < episode['t']  # killed mid-landing
    ticks = len(offline.controls)
    assert episode['ticks'] == ticks
    shown = offline.observations if dispersed else offline.states[:ticks]
    np.testing.assert_allclose(run.states[:ticks], shown, rtol=0, atol=1e-12)
    np.testing.assert_allclose(episode['state'], offline.states[-1], rtol=0, atol=1e-12)  # the true final state
    assert 'no control for' in started.log('sim') and 'controls again after' in started.log('sim')


def test_realtime_dnn_node_killed_and_restarted_the_simulator_holds_the_last_control(tmp_path, udp_nodes):
    """Realtime: the wall timer keeps stepping; with the controller SIGKILLed at t >= 3 s the vehicle flies on the
    last control received (u1 near 0.51, u2 near 0 there: a slow braking) until the restarted controller's first
    control, for as long as the restart takes (2-5 s on a loaded 2-core machine); then the landing resumes and
    reaches the target. The controller settles at the target (z_ref = 0), so that it lands from wherever it
    recovers: offline, a control held from t = 3 s for up to 10 s still lands."""
    started, watch = udp_nodes
    model_dir = write_pd_model(tmp_path / 'model', z_ref=0.0)
    recording = tmp_path / 'landing.mcap'
    realtime = {'clock_mode': 'realtime', 'time_limit_s': 60.0}
    started.start('recorder', RECORDER, {'output': str(recording)})
    dnn = started.start('dnn_1', DNN, {'model_dir': str(model_dir), 'trigger': 'timer'})
    sim = started.start('sim', SIM, {'initial_state': X0, **realtime})
    watch.spin_until(lambda: watch.t_sim >= KILL_AT_S, timeout_s=60, what=f'the landing reaching t = {KILL_AT_S} s')
    started.kill(dnn)
    started.start('dnn_2', DNN, {'model_dir': str(model_dir), 'trigger': 'timer'})
    assert sim.wait(timeout=90) == 0, started.log('sim')
    started.close()
    run = read_run(recording)
    episode = run.episode
    assert episode['reason'] == 'target' and episode['clock_mode'] == 'realtime'
    # The held control is the last one before the kill, held until the simulator takes the restarted controller's
    # first control. The recorder matches the restarted controller in its own time, so the recording's gap in
    # control stamps is not the hold; the simulator's count of ticks stepped without a fresh control
    # (longest_hold_s, simulated time) is, and it agrees with the wall time it logs for the outage.
    hold_s = episode['longest_hold_s']
    again = re.search(r'controls again after ([0-9.]+) s of wall time \(t = ([0-9.]+) s\)', started.log('sim'))
    outage_s, resumed_at_s = float(again.group(1)), float(again.group(2))
    k = int(np.argmax(np.diff(run.control_times)))  # the last control recorded before the kill
    seen = (f'realtime, controller killed at t = {run.control_times[k]:.2f} s: held {run.controls[k].tolist()} '
            f'for {hold_s:.2f} s of simulated time ({outage_s:.2f} s of wall time, controls again at '
            f't = {resumed_at_s:.3f} s)')
    print(seen)
    # the hold is one piece: the simulated time from the last control before the kill to the simulator's log of the
    # first one after it (within the tick the control answered, the tick it came in and one of rounding)
    assert abs(hold_s - (resumed_at_s - run.control_times[k])) <= 3 / RATE_HZ, seen
    # a restart takes seconds; paced by the wall timer, which skips the periods it misses on a loaded machine (its
    # next call is the next multiple of the period), so that simulated time falls behind the wall's, never ahead:
    # 6 % behind in CI with two landings in parallel on two cores. Once in a fresh-clone run the simulator's
    # clock stood nearly still through the outage (0.26 s simulated over 3.23 s of wall time), the signature of a
    # transport stall at a killed reader (docs/faults.md: 0.13 s over 2.22 s on shared memory); the hold was then
    # still the control held from the kill to the restart, so the pace against the wall is reported, not required,
    # and the hold must be at least ten periods without a fresh control (a hold, not one late control)
    assert 10 / RATE_HZ <= hold_s <= outage_s + 2 / RATE_HZ, seen
    if hold_s < 0.8 * outage_s - 0.3:
        print(f'the simulator fell behind the wall during the outage: {seen}; its log:\n{started.log("sim")}')
    answered = run.states[int(np.argmin(np.abs(run.state_times - run.control_times[k])))]
    np.testing.assert_allclose(run.controls[k], load_policy(model_dir)(answered), atol=1e-12)  # the policy's own
    assert KILL_AT_S - 2 / RATE_HZ <= run.control_times[k] and episode['target_reached_at'] > run.control_times[k + 1]
    assert 'no control for' in started.log('sim') and 'controls again after' in started.log('sim')


FLUSH_PERIOD_S = 0.25  # recorder_node's default: a chunk is written once its oldest message is this old


def _recorder_killed_and_restarted(started: Nodes, watch: Watch, tmp_path: Path, *, clock_mode: str) -> dict:
    """Fly a landing with the recorder SIGKILLed at t >= 3 s and restarted at once, the controller answering at
    100 Hz of wall time (trigger 'timer': in lockstep it paces the simulator, which waits for each control). Checks
    that the recovered first file is a gap-free prefix from tick 0 and the second a gap-free rest to the last tick;
    returns the measured gaps [s]."""
    model_dir = write_pd_model(tmp_path / 'model')
    first, second, fixed = tmp_path / 'first.mcap', tmp_path / 'second.mcap', tmp_path / 'first_fixed.mcap'
    recorder = started.start('recorder_1', RECORDER, {'output': str(first)})
    started.start('dnn', DNN, {'model_dir': str(model_dir), 'trigger': 'timer'})
    sim = started.start('sim', SIM, {'initial_state': X0, 'clock_mode': clock_mode})
    watch.spin_until(lambda: watch.t_sim >= 3.0, timeout_s=60, what='the landing reaching t = 3 s')
    killed_ns = int(started.kill(recorder) * 1e9)
    started.start('recorder_2', RECORDER, {'output': str(second)})
    assert sim.wait(timeout=90) == 0, started.log('sim')
    started.close()
    assert recover_mcap(first, fixed) > 0
    a, b = read_run(fixed), read_run(second)
    ticks = b.episode['ticks']
    assert b.episode['reason'] == 'target' and b.episode['clock_mode'] == clock_mode
    tick_a, tick_b = np.round(a.state_times * RATE_HZ).astype(int), np.round(b.state_times * RATE_HZ).astype(int)
    np.testing.assert_array_equal(tick_a, np.arange(len(tick_a)))  # a gap-free prefix from tick 0
    np.testing.assert_array_equal(tick_b, np.arange(tick_b[0], ticks + 1))  # a gap-free rest to the last tick
    from mcap_ros2.reader import read_ros2_messages
    log_a = np.array([m.log_time_ns for m in read_ros2_messages(str(fixed), topics=['/lander/state'])])
    first_b_ns = min(m.log_time_ns for m in read_ros2_messages(str(second), topics=['/lander/state']))
    gaps = {'file_s': (killed_ns - log_a.max()) / 1e9, 'restart_s': (first_b_ns - killed_ns) / 1e9,
            'ticks_lost_s': (tick_b[0] - tick_a[-1] - 1) / RATE_HZ,
            'wall_s_per_tick': float(np.median(np.diff(log_a))) / 1e9}
    print(f'{clock_mode}, recorder killed at t = {tick_a[-1] / RATE_HZ:.2f} s: {gaps["file_s"]:.2f} s lost from the '
          f'first file, {gaps["restart_s"]:.2f} s until the second recorded; ticks {tick_a[-1] + 1}..{tick_b[0] - 1} '
          f'({gaps["ticks_lost_s"]:.2f} s of simulated time) in neither file')
    return gaps


def test_realtime_recorder_killed_and_restarted_the_two_files_hold_every_tick_but_the_gap(tmp_path, udp_nodes):
    """The recorder is not in the loop: the vehicle sees nothing. Its first file (recovered) ends at most
    1.25 flush periods before the kill (the partly filled chunk in memory: 0.31 s; a 32 KiB chunk alone took 1.6 s
    of this 100 Hz run to fill), and together the two files hold every tick but those published between the last
    one of the first file and the first one of the second (measured: 0.6-3.0 s in three runs, most of it the
    restart)."""
    started, watch = udp_nodes
    gaps = _recorder_killed_and_restarted(started, watch, tmp_path, clock_mode='realtime')
    assert -0.05 < gaps['file_s'] < 1.25 * FLUSH_PERIOD_S + 0.2  # + slack: the kill and the timer on a busy machine
    # realtime: simulated time is wall time, so the ticks lost span the wall-time gap between the files
    assert 0 < gaps['ticks_lost_s'] <= gaps['file_s'] + gaps['restart_s'] + 0.1


def test_lockstep_recorder_killed_and_restarted_the_two_files_hold_every_tick_but_the_gap(tmp_path, nodes):
    """Lockstep does not wait for a recorder once the run has started: the vehicle sees nothing, and the ticks
    stepped while no recorder ran are in neither file. With the controller pacing the simulator at 100 Hz of wall
    time, that is the same fraction of a second from the killed file (at most 1.25 flush periods) plus the
    restart, in simulated time (measured: 0.5-3.6 s in three runs). A faster controller loses more ticks in the same
    wall time."""
    started, watch = nodes
    gaps = _recorder_killed_and_restarted(started, watch, tmp_path, clock_mode='lockstep')
    assert -0.05 < gaps['file_s'] < 1.25 * FLUSH_PERIOD_S + 0.2
    # the ticks lost were stepped in the wall-time gap between the files, at the pace the first file shows
    wall_gap_s = gaps['file_s'] + gaps['restart_s']
    assert 0 < gaps['ticks_lost_s'] <= wall_gap_s / gaps['wall_s_per_tick'] / RATE_HZ + 0.1


STATE_TIMEOUT_S = 0.5  # dnn_node's state_timeout_s in the simulator-kill test [s]


@pytest.mark.parametrize('clock_mode', ['lockstep', 'realtime'])
def test_sim_node_killed_the_controller_falls_silent_warns_once_and_resumes_for_a_new_simulator(
        tmp_path, domain_id, clock_mode):
    """With the simulator SIGKILLed mid-landing, dnn_node publishes nothing once its last state is older than
    state_timeout_s (the timer trigger included, which answered the dead simulator's last state before), warns
    once, and answers the states of a new simulator from its first one. There is no vehicle in the gap."""
    realtime = clock_mode == 'realtime'
    with _nodes_and_watch(tmp_path, domain_id, udp_only=realtime) as (started, watch):
        recording = tmp_path / 'controls.mcap'
        started.start('recorder', RECORDER, {'output': str(recording)})
        started.start('dnn', DNN, {'model_dir': str(write_pd_model(tmp_path / 'model')),
                                   'trigger': 'timer' if realtime else 'state', 'state_timeout_s': STATE_TIMEOUT_S})
        run = {'initial_state': X0, 'clock_mode': clock_mode}
        first = started.start('sim_1', SIM, {**run, 'time_limit_s': 60.0})
        watch.spin_until(lambda: watch.t_sim >= 2.0, timeout_s=60, what='the landing reaching t = 2 s')
        killed_ns = int(started.kill(first) * 1e9)
        time.sleep(3 * STATE_TIMEOUT_S + 1.0)
        restarted_ns = time.time_ns()
        second = started.start('sim_2', SIM, {**run, 'time_limit_s': 1.0})
        assert second.wait(timeout=60) == 0, started.log('sim_2')
        started.close()
        log = started.log('dnn')
    from mcap_ros2.reader import read_ros2_messages
    controls = [(m.log_time_ns, m.ros_msg) for m in read_ros2_messages(str(recording), topics=['/lander/control'])]
    before = [t for t, _ in controls if t < restarted_ns]
    after = [msg for t, msg in controls if t >= restarted_ns]
    silent_after_s = (max(before) - killed_ns) / 1e9
    print(f'{clock_mode}: last control {silent_after_s:.2f} s after the simulator was killed; '
          f'{len(after)} controls for the new simulator')
    assert silent_after_s <= STATE_TIMEOUT_S + 0.5  # silent within the timeout (and a check period) of the kill
    assert len(after) >= 90  # answered the new simulator's 101 states (realtime: about one control per tick)
    assert all(np.all(np.isfinite(msg.effort)) for _, msg in controls)
    assert all(msg.header.stamp.sec <= 1 for msg in after)  # the new simulator's own stamps, from 0 to 1 s
    warnings = _log_times(log, 'no valid state on /lander/state')
    assert len([t for t in warnings if killed_ns < t < restarted_ns]) == 1  # warned once in the outage
    assert any(t > restarted_ns for t in _log_times(log, 'publishing resumed'))


def _log_times(log: str, text: str) -> list[int]:
    """The times [ns since the epoch] of the ROS log lines that contain ``text``."""
    return [int(float(match) * 1e9) for match in re.findall(r'^\[\w+\] \[([0-9.]+)\] .*' + re.escape(text), log, re.M)]


def _children(pid: int) -> list[int]:
    """The pids of the processes that ``pid`` started (Linux /proc)."""
    path = Path(f'/proc/{pid}/task/{pid}/children')
    return [int(child) for child in path.read_text().split()] if path.exists() else []


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, dead but not yet reaped by its new parent, does not)."""
    try:
        return Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0] != 'Z'
    except (FileNotFoundError, ProcessLookupError):
        return False


def test_a_sigterm_to_lander_run_stops_its_nodes_and_the_recorder_closes_its_file(tmp_path, domain_id):
    """``lander run`` SIGTERMed mid-landing (a job scheduler's stop, ``timeout``): before, Python's default ended it
    at once and left the three nodes flying. Now it stops them as on Ctrl-C, the simulator first and the recorder
    last, each by SIGINT: exit status 143, no node left running, and a recording closed with its summary (read
    without recovery). SSC-MOC in realtime: its landing takes about a minute, so the signal comes mid-flight."""
    import sys

    lander = subprocess.Popen([sys.executable, '-m', 'lander_guidance.cli', 'run', '--problem', 'ssc-moc',
                               '--clock', 'realtime', '--out', str(tmp_path)], env=ros_env(domain_id),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    recording = tmp_path / 'landing.mcap'
    try:
        deadline = time.monotonic() + 120.0
        while not (recording.exists() and recording.stat().st_size > 2000 and len(_children(lander.pid)) >= 3):
            assert lander.poll() is None and time.monotonic() < deadline, 'the landing did not start'
            time.sleep(0.2)
        nodes = _children(lander.pid)
        lander.send_signal(signal.SIGTERM)
        _, stderr = lander.communicate(timeout=60)
    finally:
        if lander.poll() is None:
            lander.kill()
            lander.wait()
    assert lander.returncode == 143, stderr
    assert 'terminated' in stderr
    assert not [pid for pid in nodes if _alive(pid)]
    run = read_run(recording)
    assert not run.recovered and run.states.shape[0] > 10
