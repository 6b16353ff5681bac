"""``recorder_node``: records topics, as raw CDR, to an MCAP file (see lander_guidance.nodes.recorder).

Parameters: ``output`` (file path), ``topics`` (default /lander/state, /lander/control, /clock, /lander/episode),
``flush_period_s`` (wall time [s], default 0.25: the chunk in progress is written once its oldest message is that
old, checked four times a period, so that a SIGKILL loses at most about 1.25 periods of messages; chunks are then
capped at 1 MiB. 0: only full chunks of 32 KiB are written), ``split_after_s`` (wall time [s], default 0: one file;
> 0: the file is closed once its first message is that old and the recording goes on in ``<stem>.part001.mcap``,
``<stem>.part002.mcap``, ..., so that the writer's memory stays bounded over hours; ``read_run`` reads the parts
as one run; see lander_guidance.nodes.recording_parts).
The types of the default topics are known; any other topic is subscribed once a publisher shows its type.

Times: ``log_time`` = wall (system) time of reception [ns since the Unix epoch]; ``publish_time`` = the message's
leading stamp (``header.stamp``, or the time of a rosgraph_msgs/Clock: simulated time) where the type has one,
the reception time otherwise. Subscriptions are reliable, volatile, depth 1000.

SIGINT / SIGTERM end the recording: the messages already delivered to the node are written first (until none has
come for 0.2 s and the executor finds none waiting, at most ``drain_limit_s``, default 5 s; a second signal cuts that
short), then the file is closed cleanly (summary and footer written), and stderr says how many were written after the
stop, in what time and why the drain ended. A recorder that lags behind a loaded machine holds the end of a run (the
episode message) that way.
"""
from __future__ import annotations

import importlib
import sys
import time

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from lander_guidance.nodes.recorder import (CLOCK_TOPIC, CONTROL_TOPIC, EPISODE_TOPIC, STATE_TOPIC, ros2msg_schema,
                                            schema_starts_with_stamp, stamp_ns_from_cdr)
from lander_guidance.nodes.recording_parts import SplitRecorder
from lander_sim.spinning import StopRequest, attached, drain, spin_until

KNOWN_TYPES = {
    STATE_TOPIC: 'sensor_msgs/msg/JointState',
    CONTROL_TOPIC: 'sensor_msgs/msg/JointState',
    CLOCK_TOPIC: 'rosgraph_msgs/msg/Clock',
    EPISODE_TOPIC: 'std_msgs/msg/String',
}
DEFAULT_TOPICS = [STATE_TOPIC, CONTROL_TOPIC, CLOCK_TOPIC, EPISODE_TOPIC]
_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
FLUSH_PERIOD_S = 0.25  # default: a kill loses at most about 0.31 s of messages (not counting the restart)
CHUNK_BYTES = 32 * 1024  # chunks cut by size alone (flush_period_s 0)
CHUNK_CAP_BYTES = 1024 * 1024  # chunks cut by age: the size only a cap
DRAIN_IDLE_S = 0.2  # wall time [s] without a new message after which a stopped recorder closes its file
DRAIN_LIMIT_S = 5.0  # default wall time [s] a stopped recorder spends at most on the messages delivered before the stop


def message_class(type_name: str):
    """The Python class of 'pkg/msg/Type'."""
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


class RecorderNode(Node):
    """Subscribes (raw) to ``topics`` and writes every message to ``output``."""

    def __init__(self) -> None:
        super().__init__('recorder_node')
        self.declare_parameter('output', 'landing.mcap', ParameterDescriptor(
            description='MCAP file to write (its folder must exist)', type=ParameterType.PARAMETER_STRING,
            read_only=True))
        self.declare_parameter('topics', DEFAULT_TOPICS, ParameterDescriptor(
            description='topics to record', type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True))
        self.declare_parameter('flush_period_s', FLUSH_PERIOD_S, ParameterDescriptor(
            description='wall time [s] after which a partly filled chunk is written (0: only full chunks)',
            type=ParameterType.PARAMETER_DOUBLE, read_only=True))
        self.declare_parameter('split_after_s', 0.0, ParameterDescriptor(
            description='wall time [s] of recording after which the file is closed and the next part started '
                        '(<stem>.part001.mcap, ...; 0: one file)', type=ParameterType.PARAMETER_DOUBLE,
            read_only=True))
        self.declare_parameter('drain_limit_s', DRAIN_LIMIT_S, ParameterDescriptor(
            description='wall time [s] a stopped recorder spends at most writing the messages delivered before the '
                        'stop (it closes sooner once none has come for 0.2 s)', type=ParameterType.PARAMETER_DOUBLE,
            read_only=True))
        self.output = self.get_parameter('output').value
        self.drain_limit_s = float(self.get_parameter('drain_limit_s').value)
        if not (self.drain_limit_s > 0.0 and self.drain_limit_s < float('inf')):
            raise ValueError(f'drain_limit_s must be a finite number of seconds > 0, got {self.drain_limit_s}')
        flush_period_s = float(self.get_parameter('flush_period_s').value)
        if not flush_period_s >= 0.0:
            raise ValueError(f'flush_period_s must be >= 0 s, got {flush_period_s}')
        split_after_s = float(self.get_parameter('split_after_s').value)
        if not (split_after_s >= 0.0 and split_after_s < float('inf')):
            raise ValueError(f'split_after_s must be a finite number of seconds >= 0 (0: one file), '
                             f'got {split_after_s}')
        # cut by age, a chunk needs no small size to bound the loss: a larger cap writes fewer chunks, and the writer
        # keeps an index entry of about 0.5 KiB per chunk in memory until the close (docs/soak.md)
        self.recorder = SplitRecorder(self.output, chunk_size=CHUNK_CAP_BYTES if flush_period_s > 0 else CHUNK_BYTES,
                                      split_after_ns=int(split_after_s * 1e9))
        for stale in self.recorder.stale_parts:
            self.get_logger().warning(f'removed {stale}: a part of an earlier recording to {self.output}')
        self._flush_age_ns = int(flush_period_s * 1e9)
        self.flush_timer = self.create_timer(flush_period_s / 4, self._on_flush) if flush_period_s > 0 else None
        self._pending = list(dict.fromkeys(self.get_parameter('topics').value))
        self._stamped: dict[str, bool] = {}
        self._raw_subscriptions = []
        self._subscribe_known()
        self.discovery_timer = self.create_timer(0.5, self._on_discovery) if self._pending else None
        self.get_logger().info(f'recording to {self.output}')

    def _subscribe(self, topic: str, type_name: str) -> None:
        schema = ros2msg_schema(type_name)
        self.recorder.register(topic, type_name, schema)
        self._stamped[topic] = schema_starts_with_stamp(schema)
        self._raw_subscriptions.append(self.create_subscription(
            message_class(type_name), topic, lambda data, t=topic: self._on_message(t, data), _QOS, raw=True))

    def _subscribe_known(self) -> None:
        for topic in [t for t in self._pending if t in KNOWN_TYPES]:
            self._subscribe(topic, KNOWN_TYPES[topic])
            self._pending.remove(topic)

    def _on_discovery(self) -> None:
        try:
            types = dict(self.get_topic_names_and_types())
            for topic in list(self._pending):
                if types.get(topic):
                    self._subscribe(topic, types[topic][0])
                    self._pending.remove(topic)
            if not self._pending:
                self.discovery_timer.cancel()
        except Exception as error:  # noqa: BLE001 (a callback must never end spinning)
            self.get_logger().error(f'discovery failed: {error!r}', throttle_duration_sec=5.0)

    def _on_flush(self) -> None:
        try:
            self.recorder.flush_older_than(age_ns=self._flush_age_ns, now_ns=time.time_ns())
        except Exception as error:  # noqa: BLE001 (a callback must never end spinning)
            self.get_logger().error(f'cannot write a chunk: {error!r}', throttle_duration_sec=1.0)

    def _on_message(self, topic: str, data: bytes) -> None:
        try:
            log_time = time.time_ns()
            publish_time = stamp_ns_from_cdr(data) if self._stamped[topic] else None
            self.recorder.write(topic, data, log_time, log_time if publish_time is None else publish_time)
        except Exception as error:  # noqa: BLE001
            self.get_logger().error(f'cannot record a message of {topic}: {error!r}', throttle_duration_sec=1.0)

    def close(self) -> None:
        """Close the file (safe twice)."""
        self.recorder.close()


def main(args: list[str] | None = None) -> int:
    """Record until SIGINT/SIGTERM, write what was delivered before it; exit status 0 after a clean close."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    code = 0
    stop = StopRequest()
    try:
        with stop.installed():
            node = RecorderNode()
            with attached(node) as executor:  # one executor throughout, the drain after a stop included
                spin_until(node, stop.is_set, executor=executor)
                if stop.is_set():
                    before = node.recorder.message_count
                    ending, took_s = drain(node, lambda: node.recorder.message_count, idle_s=DRAIN_IDLE_S,
                                           limit_s=node.drain_limit_s, executor=executor)
                    print(f'recorder_node: stopped; {node.recorder.message_count - before} messages written after '
                          f'the stop in {took_s:.2f} s ({"the drain limit" if ending == "limit" else "idle"})',
                          file=sys.stderr)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (OSError, ValueError) as error:
        print(f'recorder_node: {error}', file=sys.stderr)
        code = 1
    finally:
        if node is not None:
            node.close()
            count = node.recorder.message_count
            node.destroy_node()
            print(f'recorder_node: wrote {count} messages', file=sys.stderr)
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
