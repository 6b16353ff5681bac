"""The nodes' spin loop: both executors run timers and subscriptions until told to stop."""
from __future__ import annotations

import pytest

from lander_guidance.nodes.supervisor import reserve_domain_id
from lander_sim.spinning import EXECUTOR_ENV, executor_kind, spin_until


def test_the_executor_kind_comes_from_the_environment(monkeypatch):
    monkeypatch.delenv(EXECUTOR_ENV, raising=False)
    assert executor_kind() == 'events'  # this rclpy has it
    monkeypatch.setenv(EXECUTOR_ENV, 'single')
    assert executor_kind() == 'single'
    monkeypatch.setenv(EXECUTOR_ENV, 'multi')
    with pytest.raises(ValueError, match=EXECUTOR_ENV):
        executor_kind()


@pytest.mark.parametrize('kind', ['events', 'single'])
def test_spin_until_delivers_every_message_in_order_then_stops(kind, monkeypatch):
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import UInt32

    monkeypatch.setenv(EXECUTOR_ENV, kind)
    with reserve_domain_id(None) as domain:
        monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
        monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        rclpy.init()
        try:
            node = rclpy.create_node(f'spin_test_{kind}')
            qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
            received, raw = [], []
            publisher = node.create_publisher(UInt32, '/spin_test', qos)
            node.create_subscription(UInt32, '/spin_test', lambda msg: received.append(msg.data), qos)
            node.create_subscription(UInt32, '/spin_test', raw.append, qos, raw=True)
            sent = []

            def send() -> None:  # one message per timer call: timers and subscriptions interleave
                if len(sent) < 200:
                    sent.append(len(sent))
                    publisher.publish(UInt32(data=sent[-1]))

            node.create_timer(0.001, send)
            spin_until(node, lambda: len(received) >= 200 and len(raw) >= 200, timeout_sec=0.05)
            assert received == list(range(200))
            assert len(raw) == 200 and all(isinstance(data, bytes) for data in raw)
            node.destroy_node()
        finally:
            rclpy.try_shutdown()


def test_a_sigint_while_a_node_is_built_exits_as_an_interrupt_not_a_traceback(monkeypatch, capsys):
    """rclpy's SIGINT handler shuts the context down; a constructor still running then fails ('rcl node's
    context is invalid', as `test_colcon` saw under load when its SIGINT came 4 s after a slow start). That is an
    interrupt: ``run_node`` returns its interrupted status, says so, and raises nothing."""
    import rclpy
    from std_msgs.msg import UInt32

    from lander_sim.spinning import run_node

    def build_while_interrupted():
        node = rclpy.create_node('interrupted_while_starting')
        rclpy.shutdown()  # what the SIGINT handler does to the context
        node.create_subscription(UInt32, '/never', lambda _msg: None, 1)  # fails: the context is gone
        return node

    with reserve_domain_id(None) as domain:
        monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
        monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        assert run_node(name='builder', make_node=build_while_interrupted, interrupted_status=130) == 130
    assert 'builder: interrupted while starting' in capsys.readouterr().err
    assert not rclpy.ok()


def test_a_startup_error_is_reported_and_anything_else_is_raised(monkeypatch, capsys):
    from lander_sim.spinning import run_node

    def refuse():
        raise ValueError('no model here')

    def break_down():
        raise RuntimeError('a bug')

    with reserve_domain_id(None) as domain:
        monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
        monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        assert run_node(name='refuser', make_node=refuse) == 2
        assert 'refuser: cannot start: no model here' in capsys.readouterr().err
        with pytest.raises(RuntimeError, match='a bug'):
            run_node(name='broken', make_node=break_down)
