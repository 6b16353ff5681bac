"""The lossy, late link: its drops and delays (pure), and the relay node between two processes."""
from __future__ import annotations

import signal
import time

import numpy as np
import pytest

from lander_guidance.nodes.lossy_link import LossyLink
from lander_guidance.nodes.supervisor import reserve_domain_id
from lander_sim.joint_state_cdr import encode_joint_state
from ros_helpers import probe_node, spin_until_matched, start_module

N = 20_000


def test_drops_follow_the_probability_and_delays_the_normal_law():
    link = LossyLink(drop_probability=0.3, delay_mean_s=0.02, delay_jitter_s=0.005, seed=4)
    delays = [due - t for t, due in ((k * 1e-3, link.send(b'%d' % k, now=k * 1e-3)) for k in range(N))
              if due is not None]
    # binomial: the dropped share within 4 standard deviations of 0.3
    assert abs(link.dropped / N - 0.3) < 4 * np.sqrt(0.3 * 0.7 / N)
    assert link.received == N and len(delays) == N - link.dropped
    # the mean delay within 4 standard errors of 20 ms (4 sigma from 0: the clipping at 0 does not matter)
    assert abs(np.mean(delays) - 0.02) < 4 * 0.005 / np.sqrt(len(delays))
    assert np.std(delays) == pytest.approx(0.005, rel=0.05) and min(delays) >= 0.0


def test_messages_come_out_when_due_in_the_order_of_their_delivery_times():
    link = LossyLink(drop_probability=0.0, delay_mean_s=0.01, delay_jitter_s=0.01, seed=1)
    dues = {link.send(bytes([k]), now=0.001 * k): k for k in range(50)}
    assert link.due(now=-1.0) == [] and link.in_flight == 50
    first_half = link.due(now=0.03)
    assert [dues[d] for d in sorted(d for d in dues if d <= 0.03)] == [m[0] for m in first_half]
    rest = link.due(now=10.0)
    assert len(first_half) + len(rest) == 50 and link.in_flight == 0 and link.delivered == 50
    instant = LossyLink(drop_probability=0.0, delay_mean_s=0.0, delay_jitter_s=0.0, seed=0)
    instant.send(b'x', now=5.0)
    assert instant.due(now=5.0) == [b'x']  # no delay: out at once


def test_the_same_seed_gives_the_same_link_and_bad_parameters_are_refused():
    runs = []
    for _ in range(2):
        link = LossyLink(drop_probability=0.5, delay_mean_s=0.005, delay_jitter_s=0.002, seed=9)
        runs.append([link.send(b'', now=float(k)) for k in range(200)])
    assert runs[0] == runs[1]
    for bad in (dict(drop_probability=1.0), dict(drop_probability=-0.1), dict(delay_mean_s=-1e-3),
                dict(delay_jitter_s=-1e-3)):
        with pytest.raises(ValueError):
            LossyLink(**{'drop_probability': 0.0, 'delay_mean_s': 0.0, 'delay_jitter_s': 0.0, 'seed': 0, **bad})


def test_the_relay_node_drops_exactly_the_messages_its_seed_says(tmp_path):
    """400 states through link_node (drop 0.3, seed 5): the stamps that come out are those that a LossyLink of
    the same seed keeps, since its draws follow the arrival order (one reliable publisher: the order sent)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    expected_link = LossyLink(drop_probability=0.3, delay_mean_s=0.0, delay_jitter_s=0.0, seed=5)
    expected = [k for k in range(400) if expected_link.send(b'', now=0.0) is not None]
    with reserve_domain_id(None) as domain:
        relay = start_module('lander_guidance.nodes.link_node',
                             {'input_topic': '/lander/state', 'output_topic': '/lander/state_link',
                              'drop_probability': 0.3, 'seed': 5}, domain_id=domain, log=tmp_path / 'link.log')
        try:
            with probe_node(domain_id=domain, name='link_probe') as (node, executor):
                qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
                received = []
                node.create_subscription(JointState, '/lander/state_link',
                                         lambda msg: received.append(msg.header.stamp.sec), qos)
                publisher = node.create_publisher(JointState, '/lander/state', qos)
                spin_until_matched(executor, node, publisher=publisher, input_topic='/lander/state_link',
                                   timeout_s=30.0)
                time.sleep(0.5)
                for k in range(400):
                    publisher.publish(encode_joint_state(sec=k, nanosec=0, position=[0.0] * 5))
                    if k % 50 == 49:
                        executor.spin_once(timeout_sec=0.01)
                deadline = time.monotonic() + 20
                while len(received) < len(expected) and time.monotonic() < deadline:
                    executor.spin_once(timeout_sec=0.05)
        finally:
            relay.send_signal(signal.SIGINT)
            relay.wait(timeout=15)
    assert received == expected
    assert f'400 received, {400 - len(expected)} dropped' in (tmp_path / 'link.log').read_text()


def test_a_best_effort_loop_of_depth_one_lands_as_the_offline_loop_and_a_bad_depth_is_refused(tmp_path):
    """Lockstep with /lander/state and /lander/control best-effort, depth 1 on both nodes (``qos_reliable``,
    ``qos_depth``): a state or control lost on the way is made good by the simulator's re-send (``wait``), so the
    landing ends where the offline closed loop does (final state to 1e-12; the reference: ``fly`` of the same
    model and state). ``qos_depth`` 0 is refused at start with a clear message."""
    from lander_guidance.evaluation.closed_loop import fly
    from lander_guidance.learning.policy import load_policy
    from lander_guidance.nodes.run_record import read_run
    from lander_sim.problems import get_problem
    from ros_helpers import write_pd_model

    x0 = [2.0, 10.0, 0.0, 0.0, 0.0]
    model_dir = write_pd_model(tmp_path / 'model')
    loop = {'qos_reliable': False, 'qos_depth': 1}
    recording = tmp_path / 'episode.mcap'
    with reserve_domain_id(None) as domain:
        started = [
            start_module('lander_guidance.nodes.recorder_node', {'output': str(recording),
                                                                  'topics': ['/lander/episode']},
                         domain_id=domain, log=tmp_path / 'recorder.log'),
            start_module('lander_guidance.nodes.dnn_node', {'model_dir': str(model_dir), 'trigger': 'state', **loop},
                         domain_id=domain, log=tmp_path / 'dnn.log'),
        ]
        sim = start_module('lander_sim.sim_node', {'initial_state': x0, 'control_timeout_s': 0.2,
                                                   'min_episode_subscribers': 1, 'publish_clock': False, **loop},
                           domain_id=domain, log=tmp_path / 'sim.log')
        try:
            assert sim.wait(timeout=120) == 0, (tmp_path / 'sim.log').read_text()[-3000:]
        finally:
            for process in started:
                process.send_signal(signal.SIGINT)
            for process in started:
                process.wait(timeout=15)
        bad = start_module('lander_sim.sim_node', {'qos_depth': 0}, domain_id=domain, log=tmp_path / 'bad.log')
        assert bad.wait(timeout=60) != 0
    assert 'qos_depth must be >= 1 message, got 0' in (tmp_path / 'bad.log').read_text()
    for log in ('sim.log', 'dnn.log'):
        assert '/lander/state and /lander/control: best-effort, depth 1' in (tmp_path / log).read_text()
    episode = read_run(recording).episode
    offline = fly(problem=get_problem('quad-qc'), policy=load_policy(model_dir), initial_state=np.array(x0))
    assert episode['reason'] == offline.end_reason == 'target'
    np.testing.assert_allclose(episode['state'], offline.states[-1], rtol=0, atol=1e-12)
