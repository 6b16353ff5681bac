"""Lockstep tick cost against the round trip of a small message between two processes, side by side.

First the round trip: this process publishes a ``sensor_msgs/JointState`` with the state's size (reliable,
the nodes' QoS) and a second process echoes it back; the time until the echo arrives, ``--pings`` times (the
first 100 are warm-up). Then, on the same machine right after, ``lander campaign`` flies ``--landings``
landings through the three nodes in lockstep; its tick cost is the wall time inside the landings per tick
(state out, control back, step). Printed: the median and 90th percentile round trip, the tick cost and
their ratio (the issue's goal: at most 2).

    .venv/bin/python bench/ros_round_trip.py [--problem quad-qc] [--pings 2000] [--landings 20]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

WARM_UP = 100


def echo() -> None:
    """The second process: every /bench/ping comes back on /bench/pong, unchanged."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node('bench_echo')
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    pong = node.create_publisher(JointState, '/bench/pong', qos)
    node.create_subscription(JointState, '/bench/ping', pong.publish, qos)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def round_trips(*, pings: int, n_values: int) -> np.ndarray:
    """Seconds per round trip, ``pings`` of them after the warm-up, through an echo process."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    child = subprocess.Popen([sys.executable, __file__, '--echo'], env=os.environ.copy())
    rclpy.init()
    node = rclpy.create_node('bench_ping')
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    ping = node.create_publisher(JointState, '/bench/ping', qos)
    received = []
    node.create_subscription(JointState, '/bench/pong', lambda msg: received.append(time.perf_counter()), qos)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 30.0
        while ping.get_subscription_count() < 1 or node.count_publishers('/bench/pong') < 1:
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise RuntimeError('the echo process did not appear within 30 s')
        time.sleep(0.3)
        msg = JointState(name=[f's{i}' for i in range(n_values)], position=[0.0] * n_values)
        times = []
        for i in range(WARM_UP + pings):
            sent = time.perf_counter()
            count = len(received)
            ping.publish(msg)
            while len(received) == count:
                executor.spin_once(timeout_sec=1.0)
            times.append(received[-1] - sent)
        return np.array(times[WARM_UP:])
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        child.terminate()
        try:
            child.wait(timeout=10)
        except subprocess.TimeoutExpired:  # an echo stuck in its middleware's shutdown: do not leave it running
            child.kill()
            child.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--problem', default='quad-qc')
    parser.add_argument('--pings', type=int, default=2000)
    parser.add_argument('--landings', type=int, default=20)
    parser.add_argument('--echo', action='store_true', help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.echo:
        echo()
        return
    from lander_guidance.nodes.supervisor import reserve_domain_id
    from lander_sim.problems import get_problem

    n_values = get_problem(args.problem).model.n_state
    with reserve_domain_id(None) as domain:
        os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        rtt = round_trips(pings=args.pings, n_values=n_values)
    with tempfile.TemporaryDirectory(prefix='ros_round_trip_') as tmp:
        out = Path(tmp) / 'campaign'
        done = subprocess.run([sys.executable, '-m', 'lander_guidance.cli', 'campaign', '--problem', args.problem,
                               '--n', str(args.landings), '--out', str(out)], capture_output=True, text=True)
        if done.returncode != 0:
            raise SystemExit(f'campaign failed:\n{done.stdout}\n{done.stderr}')
        throughput = json.loads((out / 'campaign.json').read_text())['throughput']
    median, p90 = np.median(rtt) * 1e3, np.percentile(rtt, 90) * 1e3
    tick = throughput['tick_ms']
    print(f'round trip of a {n_values}-value JointState between two processes: median {median:.3f} ms, '
          f'90th percentile {p90:.3f} ms ({args.pings} pings)')
    print(f"{args.problem} lockstep tick through the nodes: {tick:.3f} ms ({throughput['ticks_per_s']:.0f} ticks/s, "
          f"{throughput['ticks']} ticks in {args.landings} landings); "
          f"{throughput['landings_per_minute']:.1f} landings/min over the whole node run")
    print(f'tick / median round trip: {tick / median:.2f} (goal: at most 2)')
    print(json.dumps({'rtt_median_ms': median, 'rtt_p90_ms': p90, 'tick_ms': tick, 'ratio': tick / median,
                      **throughput}))


if __name__ == '__main__':
    main()
