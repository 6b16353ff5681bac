"""``link_node``: a relay between two topics of ``sensor_msgs/JointState`` that drops and delays messages, to fly the
guidance loop over a lossy, late link (``lander_guidance.nodes.lossy_link``).

Parameters: ``input_topic``, ``output_topic``; ``drop_probability`` (per message), ``delay_mean_s`` and
``delay_jitter_s`` [s] (a normal law clipped at 0), ``seed``; ``reliable`` and ``depth``: the QoS of both ends
(reliable or best-effort, history depth [messages]); ``poll_period_s`` [s]: how often delayed messages are looked
at (a message due sooner waits for the next look; with no delay a kept message goes out at once).

The messages are relayed serialized, unchanged. Put it between the simulator and the guidance node by remapping
one of them (``python -m lander_guidance.nodes.link_node --ros-args -p input_topic:=/lander/state -p
output_topic:=/lander/state_link ...`` and the guidance node with ``-r /lander/state:=/lander/state_link``).
"""
from __future__ import annotations

import sys
import time

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from lander_guidance.nodes.lossy_link import LossyLink
from lander_sim.spinning import run_node


def _descriptor(description: str, kind: int) -> ParameterDescriptor:
    return ParameterDescriptor(description=description, type=kind, read_only=True)


class LinkNode(Node):
    """Relays ``input_topic`` to ``output_topic`` through a :class:`LossyLink`."""

    def __init__(self) -> None:
        super().__init__('link_node')
        p = ParameterType
        self.declare_parameter('input_topic', '/lander/state', _descriptor('topic read', p.PARAMETER_STRING))
        self.declare_parameter('output_topic', '/lander/state_link', _descriptor('topic written', p.PARAMETER_STRING))
        self.declare_parameter('drop_probability', 0.0, _descriptor('probability [0, 1) that a message is dropped', p.PARAMETER_DOUBLE))
        self.declare_parameter('delay_mean_s', 0.0, _descriptor('mean delay [s] of a kept message', p.PARAMETER_DOUBLE))
        self.declare_parameter('delay_jitter_s', 0.0, _descriptor('standard deviation [s] of the delay (normal, clipped at 0)', p.PARAMETER_DOUBLE))
        self.declare_parameter('seed', 0, _descriptor('seed of the drops and delays', p.PARAMETER_INTEGER))
        self.declare_parameter('reliable', True, _descriptor('QoS of both ends: reliable (true) or best-effort (false)', p.PARAMETER_BOOL))
        self.declare_parameter('depth', 1000, _descriptor('QoS history depth [messages] of both ends', p.PARAMETER_INTEGER))
        self.declare_parameter('poll_period_s', 0.0005, _descriptor('period [s] at which delayed messages are sent when due', p.PARAMETER_DOUBLE))
        gp = self.get_parameter
        self.link = LossyLink(drop_probability=float(gp('drop_probability').value),
                              delay_mean_s=float(gp('delay_mean_s').value),
                              delay_jitter_s=float(gp('delay_jitter_s').value), seed=int(gp('seed').value))
        depth, poll_s = int(gp('depth').value), float(gp('poll_period_s').value)
        if depth < 1 or not poll_s > 0:
            raise ValueError('depth must be >= 1 and poll_period_s > 0')
        reliability = ReliabilityPolicy.RELIABLE if gp('reliable').value else ReliabilityPolicy.BEST_EFFORT
        qos = QoSProfile(depth=depth, reliability=reliability)
        self.publisher = self.create_publisher(JointState, gp('output_topic').value, qos)
        self.subscription = self.create_subscription(JointState, gp('input_topic').value, self._on_message, qos,
                                                     raw=True)
        self.timer = self.create_timer(poll_s, self._on_poll)
        self.get_logger().info(
            f'{gp("input_topic").value} -> {gp("output_topic").value}: drop {self.link.drop_probability:g}, delay '
            f'{self.link.delay_mean_s:g} ± {self.link.delay_jitter_s:g} s, '
            f'{"reliable" if gp("reliable").value else "best-effort"}, depth {depth}')

    def _deliver(self, now: float) -> None:
        for data in self.link.due(now=now):
            self.publisher.publish(data)

    def _on_message(self, data: bytes) -> None:
        try:
            now = time.monotonic()
            self.link.send(data, now=now)
            self._deliver(now)
        except Exception as error:  # noqa: BLE001 (a callback must never end spinning)
            self.get_logger().error(f'relay failed: {error!r}', throttle_duration_sec=1.0)

    def _on_poll(self) -> None:
        try:
            if self.link.in_flight:
                self._deliver(time.monotonic())
        except Exception as error:  # noqa: BLE001
            self.get_logger().error(f'relay failed: {error!r}', throttle_duration_sec=1.0)


def _print_counts(node: 'LinkNode') -> None:
    link = node.link
    print(f'link_node: {link.received} received, {link.dropped} dropped, {link.delivered} delivered', file=sys.stderr)


def main(args: list[str] | None = None) -> int:
    """Relay until SIGINT; exit status 2 on bad parameters."""
    return run_node(name='link_node', make_node=LinkNode, args=args, on_exit=_print_counts)


if __name__ == '__main__':
    sys.exit(main())
