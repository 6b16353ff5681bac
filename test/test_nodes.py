"""The three nodes as processes: a lockstep landing, bad input to the policy node, a missing model, realtime."""
from __future__ import annotations

import math
import subprocess
import sys
import time

import numpy as np
import pytest

from lander_guidance.evaluation.closed_loop import fly
from lander_guidance.learning.policy import load_policy
from lander_guidance.nodes.run_record import read_run
from lander_guidance.nodes.supervisor import reserve_domain_id, run_landing
from lander_sim.problems import get_problem
from ros_helpers import ROOT, policy_probe, probe_node, ros_env, spin_for, start_module, write_pd_model, write_random_model

X0 = [2.0, 10.0, 0.0, 0.0, 0.0]


@pytest.fixture
def domain_id():
    with reserve_domain_id(None) as domain:  # distinct from every other run holding one
        yield domain


def test_lockstep_landing_matches_the_offline_loop(tmp_path, domain_id):
    model_dir = write_pd_model(tmp_path / 'model')
    path = run_landing(problem='quad-qc', initial_state=X0, out_dir=tmp_path / 'run', model_dir=model_dir,
                       domain_id=domain_id, timeout_s=60.0)
    run = read_run(path)
    offline = fly(problem=get_problem('quad-qc'), policy=load_policy(model_dir), initial_state=np.array(X0))
    expected, reason = offline.states, offline.end_reason
    assert run.episode['reason'] == reason == 'target'
    assert run.states.shape == expected.shape and run.state_names == ('x', 'z', 'vx', 'vz', 'theta')
    np.testing.assert_allclose(run.states, expected, rtol=0, atol=1e-12)  # deterministic, identical stepping
    np.testing.assert_allclose(run.state_times, np.arange(len(expected)) / 100.0, atol=1e-9)
    np.testing.assert_allclose(run.control_times, run.state_times)  # every state answered, the last one included
    assert run.episode['t'] == pytest.approx(run.state_times[-1])
    assert run.episode['control_timeouts'] == 0 and run.episode['ignored_controls'] == 0
    ticks = run.episode['ticks']
    # every tick recorded (state and control), and nothing else per tick: a supervised run publishes no /clock
    assert _topic_counts(path) == {'/lander/state': ticks + 1, '/lander/control': ticks + 1, '/lander/episode': 1}
    log_times = _state_log_times(path)
    assert (log_times[-1] - log_times[0]) / 1e9 < run.episode['t']  # faster than real time


def _state_message(values, stamp_s: float):
    from sensor_msgs.msg import JointState
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(stamp_s), int(round((stamp_s % 1) * 1e9))
    msg.name = ['x', 'z', 'vx', 'vz', 'theta']
    msg.position = [float(v) for v in values]
    return msg


def test_dnn_node_survives_bad_states(tmp_path, domain_id, monkeypatch):
    model_dir = write_random_model(tmp_path / 'model')
    log = tmp_path / 'dnn_node.log'
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    dnn = start_module('lander_guidance.nodes.dnn_node', {'model_dir': str(model_dir), 'trigger': 'state'},
                       domain_id=domain_id, log=log)
    try:
        with policy_probe(domain_id=domain_id, name='bad_state_probe') as (pub, executor, arrivals):
            assert dnn.poll() is None, log.read_text()
            bad = [[math.nan, 10, 0, 0, 0], [math.inf, 1, 0, 0, 0], [1.0, 2.0, 3.0]]
            for i, values in enumerate(bad):
                pub.publish(_state_message(values, 1.0 + i))
            wrong_names = _state_message(X0, 5.0)
            wrong_names.name = ['a', 'b', 'c', 'd', 'e']
            pub.publish(wrong_names)
            pub.publish(b'\x00\x01\x00\x00' + bytes(range(40)))  # not a readable JointState
            pub.publish(_state_message([100.0, 500.0, 50.0, 0.0, 3.0], 6.0))  # outside the envelope
            pub.publish(_state_message(X0, 7.0))
            spin_for(executor, 5.0, until=lambda: len(arrivals) >= 2)
            assert dnn.poll() is None, log.read_text()
    finally:
        dnn.send_signal(2)
        code = dnn.wait(timeout=10)
    controls = [m for _, m in arrivals]
    assert [m.header.stamp.sec for m in controls] == [6, 7]  # nothing for the rejected states
    model = get_problem('quad-qc').model
    for msg in controls:
        u = np.array(msg.effort)
        assert msg.name == ['u1', 'u2'] and np.all(np.isfinite(u))
        assert np.all(u >= model.control_lower) and np.all(u <= model.control_upper)
    np.testing.assert_allclose(controls[1].effort, load_policy(model_dir)(np.array(X0)))
    text = log.read_text()
    assert code == 0, text
    assert 'rejecting state' in text and 'outside the envelope' in text and 'ill-formed string' in text


def test_dnn_node_timer_publishes_at_its_rate_and_rides_out_a_nan_state(tmp_path, domain_id, monkeypatch):
    model_dir = write_random_model(tmp_path / 'model')
    log = tmp_path / 'dnn_node.log'
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    # state_timeout_s above the 2 s of the test: the one valid state is answered throughout (past it, nothing is)
    dnn = start_module('lander_guidance.nodes.dnn_node', {'model_dir': str(model_dir), 'rate_hz': 50.0, 'state_timeout_s': 5.0},
                       domain_id=domain_id, log=log)
    try:
        with policy_probe(domain_id=domain_id, name='timer_probe') as (pub, executor, arrivals):
            pub.publish(_state_message(X0, 1.0))
            start = time.monotonic()
            spin_for(executor, 1.0)
            pub.publish(_state_message([math.nan, 10, 0, 0, 0], 2.0))  # rejected: the last valid state stays
            spin_for(executor, 1.0)
            assert dnn.poll() is None, log.read_text()
    finally:
        dnn.send_signal(2)
        dnn.wait(timeout=10)
    window = [m for t, m in arrivals if start + 0.2 <= t <= start + 1.8]
    assert 0.8 * 50 * 1.6 <= len(window) <= 1.2 * 50 * 1.6  # 50 Hz, within 20 % on a loaded machine
    assert all(m.header.stamp.sec == 1 for m in window)  # every control answers the one valid state
    assert all(np.all(np.isfinite(m.effort)) for _, m in arrivals)


def test_missing_model_is_a_clear_start_error(tmp_path, domain_id):
    missing = tmp_path / 'no_model_here'
    result = subprocess.run(
        [sys.executable, '-m', 'lander_guidance.nodes.dnn_node', '--ros-args', '-p', f'model_dir:={missing}'],
        env=ros_env(domain_id), cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert result.returncode != 0
    assert 'cannot start' in result.stderr and str(missing) in result.stderr


@pytest.mark.parametrize('parameters, message', [
    (['law:=pid'], "unknown guidance law 'pid'"),
    (['law:=convex', 'problem:=quad-qc'], 'the convex law is for ssc-moc only, not quad-qc'),
])
def test_an_unknown_law_or_one_outside_its_problem_is_a_clear_start_error(domain_id, parameters, message):
    arguments = [part for parameter in parameters for part in ('-p', parameter)]
    result = subprocess.run([sys.executable, '-m', 'lander_guidance.nodes.dnn_node', '--ros-args', *arguments],
                            env=ros_env(domain_id), cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert result.returncode == 1 and 'cannot start' in result.stderr and message in result.stderr


def test_dnn_node_does_not_import_torch(domain_id):
    code = ('import sys, lander_guidance.nodes.dnn_node; '
            'sys.exit(1 if "torch" in sys.modules else 0)')
    assert subprocess.run([sys.executable, '-c', code], env=ros_env(domain_id), cwd=ROOT, timeout=30).returncode == 0


def test_sim_node_rejects_a_bad_initial_state(domain_id):
    result = subprocess.run(
        [sys.executable, '-m', 'lander_sim.sim_node', '--ros-args', '-p', 'initial_state:=[1.0,2.0]'],
        env=ros_env(domain_id), cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert result.returncode == 2 and 'initial_state must be 5 finite values' in result.stderr


def test_realtime_short_run(tmp_path, domain_id):
    model_dir = write_pd_model(tmp_path / 'model')
    path = run_landing(problem='quad-qc', initial_state=X0, out_dir=tmp_path / 'run', model_dir=model_dir,
                       domain_id=domain_id, clock_mode='realtime', timeout_s=60.0,
                       sim_parameters={'time_limit_s': 1.0, 'publish_clock': True})
    run = read_run(path)
    assert run.episode['reason'] == 'time limit' and run.episode['clock_mode'] == 'realtime'
    assert run.episode['t'] == pytest.approx(1.0)
    assert len(run.states) == 101 and np.all(np.isfinite(run.states))
    assert len(run.controls) >= 90  # about one control per state, answered from the latest state
    log_times = [m for m in _state_log_times(path)]
    assert (log_times[-1] - log_times[0]) / 1e9 == pytest.approx(1.0, abs=0.3)  # paced by the wall clock
    np.testing.assert_array_equal(_clock_times(path), run.state_times)  # with publish_clock: one per state


def _topic_counts(path) -> dict:
    from mcap.reader import make_reader
    with open(path, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    return {summary.channels[i].topic: n for i, n in summary.statistics.channel_message_counts.items() if n}


def _clock_times(path) -> np.ndarray:
    from mcap_ros2.reader import read_ros2_messages
    return np.array([m.ros_msg.clock.sec + 1e-9 * m.ros_msg.clock.nanosec
                     for m in read_ros2_messages(str(path), topics=['/clock'])])


def _state_log_times(path):
    from mcap_ros2.reader import read_ros2_messages
    return [m.log_time_ns for m in read_ros2_messages(str(path), topics=['/lander/state'])]


def test_a_dispersed_landing_through_the_nodes_equals_its_offline_twin(tmp_path, domain_id):
    """The same set and seed through sim_node: /lander/state carries the offline flight's observations, the
    controls are the same, and the episode's true final state is the offline one."""
    from lander_guidance.learning.policy import default_model_dir
    from lander_sim.dispersions import default_dispersions, landing_seed

    problem = get_problem('quad-qc')
    path = run_landing(problem='quad-qc', initial_state=X0, out_dir=tmp_path / 'run', domain_id=domain_id,
                       timeout_s=90.0, sim_parameters={'dispersions': 'default', 'dispersion_level': 2.0,
                                                       'dispersion_seed': 9})
    run = read_run(path)
    offline = fly(problem=problem, policy=load_policy(default_model_dir('quad-qc')), initial_state=np.array(X0),
                  dispersions=default_dispersions(problem).scaled(2.0), dispersion_seed=landing_seed(9, 0))
    ticks = len(offline.controls)
    assert run.episode['reason'] == offline.end_reason and run.episode['ticks'] == ticks
    np.testing.assert_allclose(run.states[:ticks], offline.observations, rtol=0, atol=1e-12)
    np.testing.assert_allclose(run.controls[:ticks], offline.controls, rtol=0, atol=1e-12)
    np.testing.assert_allclose(run.episode['state'], offline.states[-1], rtol=0, atol=1e-12)
    assert not np.allclose(offline.observations, offline.states[:ticks], atol=1e-3)  # it was dispersed


def test_sim_node_rejects_a_malformed_dispersion_file(tmp_path, domain_id):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('navigation_sigma: {x: -1.0}\n')
    result = subprocess.run(
        [sys.executable, '-m', 'lander_sim.sim_node', '--ros-args', '-p', f'dispersions:={bad}'],
        env=ros_env(domain_id), cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert result.returncode == 2 and 'navigation_sigma.x must be a finite number >= 0' in result.stderr


@pytest.mark.parametrize('law, problem_name', [('zem-zev', 'ssc-moc'), ('mpc', 'quad-qc')])
def test_a_baseline_law_through_the_nodes_lands_and_equals_its_offline_flight(tmp_path, domain_id, law,
                                                                              problem_name):
    """The guidance node with ``law`` flies the nominal landing from the problem's fixed state: it lands, and the
    recording is the offline flight of the same law (lander_guidance.baselines.laws, started as the node starts it)
    from the same state, tick by tick (the same stepping and the same arithmetic: 1e-12 relative). MPC keeps a
    plan and counts its calls: its first solve, in the node's first callback, may outlast the simulator's control
    timeout, and a re-sent state is answered without a new step, so the plan's clock stays the offline one's."""
    from lander_guidance.baselines.laws import make_policy

    problem = get_problem(problem_name)
    x0 = problem.default_initial_state
    path = run_landing(problem=problem_name, initial_state=x0, out_dir=tmp_path / 'run', domain_id=domain_id,
                       timeout_s=120.0, law=law)
    run = read_run(path)
    offline = fly(problem=problem, initial_state=x0,
                  policy=make_policy(law=law, problem=problem, dnn=None, optimal=None, control_rate_hz=100.0))
    assert run.episode['reason'] == offline.end_reason == 'target'
    assert run.states.shape == offline.states.shape
    np.testing.assert_allclose(run.states, offline.states, rtol=1e-12, atol=1e-9)
    # a re-sent state's answer is recorded again with its stamp: the same control both times
    again = np.flatnonzero(np.diff(run.control_times) == 0.0) + 1
    np.testing.assert_array_equal(run.controls[again], run.controls[again - 1])
    controls = np.delete(run.controls, again, axis=0)
    np.testing.assert_allclose(controls[:len(offline.controls)], offline.controls, rtol=1e-12, atol=1e-12)
    assert f'law {law}' in (tmp_path / 'run' / 'dnn_node.log').read_text()


def _dnn_node_equals_offline(*, problem_name: str, initial_state, settings: dict, tmp_path, domain_id, log: str):
    """``dnn_node`` with ``settings`` as parameters flies ``initial_state`` as the offline flight of the same
    settings (``make_policy``, as the node builds it), tick by tick, to the target, and says ``log`` in its log;
    returns (the offline flight, the bare network)."""
    from lander_guidance.baselines.laws import make_policy
    from lander_guidance.learning.policy import default_model_dir

    problem = get_problem(problem_name)
    path = run_landing(problem=problem_name, initial_state=initial_state, out_dir=tmp_path / 'run',
                       domain_id=domain_id, timeout_s=120.0, guidance_parameters=settings)
    run = read_run(path)
    dnn = load_policy(default_model_dir(problem_name))
    offline = fly(problem=problem, initial_state=initial_state,
                  policy=make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=100.0,
                                     **settings))
    assert run.episode['reason'] == offline.end_reason == 'target'
    assert run.states.shape == offline.states.shape
    np.testing.assert_allclose(run.states, offline.states, rtol=1e-12, atol=1e-9)
    assert log in (tmp_path / 'run' / 'dnn_node.log').read_text()
    return offline, dnn


def test_the_final_burn_margin_through_the_guidance_node_equals_its_offline_flight(tmp_path, domain_id):
    """``dnn_node -p thrust_margin:=0.03 -p thrust_margin_rule:=final-burn`` flies SSC-MOC's fixed state as the
    offline flight of the same setting (make_policy, as the node builds it): the same states tick by tick, the latch
    kept over the landing in the node as offline."""
    _dnn_node_equals_offline(problem_name='ssc-moc', initial_state=get_problem('ssc-moc').default_initial_state,
                             settings={'thrust_margin': 0.03, 'thrust_margin_rule': 'final-burn'},
                             tmp_path=tmp_path, domain_id=domain_id, log='thrust margin 0.03 (final-burn)')


def test_the_terminal_regulator_through_the_guidance_node_equals_its_offline_flight(tmp_path, domain_id):
    """``dnn_node -p terminal_radius_tu:=3.0`` flies SSC-MOC's fixed state as the offline flight of the same
    setting, tick by tick, and not as the bare network: the handover acts on the landing's last approach."""
    x0 = get_problem('ssc-moc').default_initial_state
    offline, dnn = _dnn_node_equals_offline(problem_name='ssc-moc', initial_state=x0,
                                            settings={'terminal_radius_tu': 3.0}, tmp_path=tmp_path,
                                            domain_id=domain_id, log='terminal regulator within 3 tolerance units')
    bare = fly(problem=get_problem('ssc-moc'), initial_state=x0, policy=dnn)
    assert bare.states.shape != offline.states.shape or not np.allclose(bare.states, offline.states)


def test_the_terminal_reach_through_the_guidance_node_equals_its_offline_flight(tmp_path, domain_id):
    """``dnn_node -p terminal_radius_tu:=3.0 -p terminal_reach_s:=15.0`` (the parameter as config/flight/tvr_qc.yaml
    gives it) flies SSC-MOC's fixed state as the offline flight of the same setting, tick by tick: the reach keeps
    state over the landing in the node as offline."""
    _dnn_node_equals_offline(problem_name='ssc-moc', initial_state=get_problem('ssc-moc').default_initial_state,
                             settings={'terminal_radius_tu': 3.0, 'terminal_reach_s': 15.0}, tmp_path=tmp_path,
                             domain_id=domain_id, log='terminal regulator within 3 tolerance units or its 15 s reach')


def test_the_reach_pace_through_the_guidance_node_equals_its_offline_flight(tmp_path, domain_id):
    """``dnn_node -p terminal_reach_pace_s:=1.0`` with the reach (as config/flight/tvr_qc.yaml gives them) flies a
    TVR-QC state the reach takes at once (0.5 m below the target and rising: landing 162's takeover,
    test_terminal.TVR_QC_TAKEN_OVER) as the offline flight of the same settings, tick by tick, 3 s or more sooner in
    than with Bryson's regulator (measured 6.8 s)."""
    from lander_guidance.baselines.laws import make_policy

    x0 = np.array([-0.248068, -0.509277, 0.713617, 1.083673, 0.000858159, -0.00231318, 7908.708])
    settings = {'terminal_radius_tu': 3.0, 'terminal_reach_s': 15.0}
    offline, dnn = _dnn_node_equals_offline(problem_name='tvr-qc', initial_state=x0,
                                            settings={**settings, 'terminal_reach_pace_s': 1.0}, tmp_path=tmp_path,
                                            domain_id=domain_id, log='or its 15 s reach (attitude pace 1 s)')
    problem = get_problem('tvr-qc')
    bryson = fly(problem=problem, initial_state=x0,
                 policy=make_policy(law='dnn', problem=problem, dnn=dnn, optimal=None, control_rate_hz=100.0,
                                    **settings))
    assert bryson.times[-1] > offline.times[-1] + 3.0


def test_the_domain_guard_through_the_guidance_node_equals_its_offline_flight(tmp_path, domain_id):
    """``dnn_node -p fallback_model:=tvr-qc -p fallback_radius_tu:=0.5 -p fallback_window_s:=0.2`` (as
    config/flight/tvr_moc.yaml gives them) flies ``lander evaluate``'s first TVR-MOC state of seed 0, off the
    vertical descent, as the offline flight of the same settings, tick by tick, to the target: the TVR-QC network
    flies it (test_domain_guard), loaded by the node from its problem's name."""
    from lander_guidance.evaluation.offline import draw_initial_states

    x0 = draw_initial_states(problem_name='tvr-moc', n=1, seed=0)[0]
    _dnn_node_equals_offline(problem_name='tvr-moc', initial_state=x0,
                             settings={'terminal_radius_tu': 3.0, 'fallback_model': 'tvr-qc',
                                       'fallback_radius_tu': 0.5, 'fallback_window_s': 0.2},
                             tmp_path=tmp_path, domain_id=domain_id,
                             log='tvr-qc flies the landings that start beyond 0.5 tolerance units of its domain')


def test_a_sigint_right_after_delivery_loses_no_message(tmp_path, domain_id):
    """The recorder, stopped by SIGINT as soon as its reader has acknowledged a burst (delivered to its process,
    not yet taken by its callbacks), writes every message of the burst before it closes the file: the end of a
    landing (the episode message) is such a burst when the recorder lags behind a loaded machine."""
    import signal

    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    burst = 800
    output = tmp_path / 'burst.mcap'
    # a drain limit of 20 s (default 5 s): on a loaded machine the writing itself may take seconds, and the test is
    # of what is written, not of how fast
    recorder = start_module('lander_guidance.nodes.recorder_node', {'output': str(output), 'drain_limit_s': 20.0},
                            domain_id=domain_id, log=tmp_path / 'recorder.log')
    try:
        with probe_node(domain_id=domain_id, name='burst_publisher') as (node, executor):
            publisher = node.create_publisher(JointState, '/lander/state',
                                              QoSProfile(depth=burst, reliability=ReliabilityPolicy.RELIABLE))
            spin_for(executor, 20.0, until=lambda: publisher.get_subscription_count() >= 1)
            assert publisher.get_subscription_count() >= 1, (tmp_path / 'recorder.log').read_text()
            time.sleep(0.5)  # the reader's matching settles on both sides
            for k in range(burst):
                publisher.publish(JointState(name=['x'], position=[float(k)]))
            assert publisher.wait_for_all_acked(Duration(seconds=10.0))
            recorder.send_signal(signal.SIGINT)
            assert recorder.wait(timeout=30) == 0, (tmp_path / 'recorder.log').read_text()
    finally:
        if recorder.poll() is None:
            recorder.kill()
    assert _topic_counts(output).get('/lander/state', 0) == burst, (tmp_path / 'recorder.log').read_text()
