"""QoS of the guidance loop's topics, /lander/state and /lander/control: reliable or best-effort, a history depth.

``sim_node`` and ``dnn_node`` declare the same two parameters for them (``qos_reliable``, default true;
``qos_depth`` [messages], default 1000); a writer and a reader match only when the writer is at least as reliable
as the reader (a best-effort writer and a reliable reader do not). The other topics (/clock, /lander/episode) stay
reliable, depth 1000.
"""
from __future__ import annotations

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

DEFAULT_DEPTH = 1000
# /clock and /lander/episode: always reliable, depth DEFAULT_DEPTH
RELIABLE_QOS = QoSProfile(depth=DEFAULT_DEPTH, reliability=ReliabilityPolicy.RELIABLE)


def declare_loop_qos(node: Node) -> QoSProfile:
    """Declare ``qos_reliable`` and ``qos_depth`` on ``node``; the profile they give. ValueError for a depth < 1."""
    node.declare_parameter('qos_reliable', True, ParameterDescriptor(
        description='QoS of /lander/state and /lander/control: reliable (true) or best-effort (false)',
        type=ParameterType.PARAMETER_BOOL, read_only=True))
    node.declare_parameter('qos_depth', DEFAULT_DEPTH, ParameterDescriptor(
        description='QoS history depth [messages] of /lander/state and /lander/control',
        type=ParameterType.PARAMETER_INTEGER, read_only=True))
    depth = int(node.get_parameter('qos_depth').value)
    if depth < 1:
        raise ValueError(f'qos_depth must be >= 1 message, got {depth}')
    reliable = bool(node.get_parameter('qos_reliable').value)
    node.get_logger().info(f'/lander/state and /lander/control: {"reliable" if reliable else "best-effort"}, '
                           f'depth {depth}')
    return QoSProfile(depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT)
