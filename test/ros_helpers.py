"""Helpers of the node tests: small model directories, child-process environments, and a probe node in the test
process that publishes states to a dnn_node and collects its controls."""
from __future__ import annotations

import contextlib
import os
import subprocess
import time
from pathlib import Path

import numpy as np

from lander_guidance.learning.policy import save_policy
from lander_guidance.nodes.supervisor import node_command
from lander_sim.problems import get_problem

ROOT = Path(__file__).resolve().parents[1]
HOVER_U1 = 9.81 / 20.0  # thrust fraction that balances gravity (quad: m g / C1)
# PD gains of the test model (SI): u1 = hover - KZ (z - Z_REF) - KVZ vz,  u2 = -(KX x + KVX vx) - KTH theta
KZ, KVZ, Z_REF = 0.08, 0.25, -0.3
KX, KVX, KTH = 0.05, 0.15, 1.5


def ros_env(domain_id: int) -> dict:
    """The environment of a child process isolated on ``domain_id``, discovery on this host only."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONPATH'] = os.pathsep.join([str(ROOT), env.get('PYTHONPATH', '')]).rstrip(os.pathsep)
    env['PYTHONUNBUFFERED'] = '1'
    return env


def _linear_network(name: str, gains: np.ndarray, offset: float, bounds: tuple[float, float]) -> dict:
    """u = offset + gains·x as a one-hidden-layer ReLU network: relu(a) - relu(-a) = a."""
    w0 = np.stack([gains, -gains], axis=1)  # (n_state, 2)
    w1 = np.array([[1.0], [-1.0]])
    n = gains.size
    return {'name': name, 'hidden': 'relu', 'output': 'linear', 'bounds': bounds,
            'weights': [w0, w1], 'biases': [np.zeros(2), np.array([offset])],
            'input_mean': np.zeros(n), 'input_std': np.ones(n),
            'output_mean': 0.0, 'output_std': 1.0, 'output_scale': 1.0}


def write_pd_model(path: Path, *, problem: str = 'quad-qc', z_ref: float = Z_REF) -> Path:
    """A model directory whose 'network' is an exact PD controller that lands the quad within a few seconds.

    :param z_ref: altitude [m] it settles at; below 0 (the default) it passes through the target on its way down,
        at 0 the target is where it settles (reached from wherever the controller recovers).
    """
    model = get_problem(problem).model
    u1 = _linear_network('u1', np.array([0.0, -KZ, 0.0, -KVZ, 0.0]), HOVER_U1 + KZ * z_ref,
                         (model.control_lower[0], model.control_upper[0]))
    u2 = _linear_network('u2', np.array([-KX, 0.0, -KVX, 0.0, -KTH]), 0.0,
                         (model.control_lower[1], model.control_upper[1]))
    return save_policy(path, problem=problem, state_columns=model.state_names, networks=[u1, u2],
                       metadata={'note': 'test PD controller'})


def write_random_model(path: Path, *, problem: str = 'quad-qc', units: int = 8, seed: int = 0) -> Path:
    """A small model directory with random weights (two hidden tanh layers per control)."""
    model = get_problem(problem).model
    rng = np.random.default_rng(seed)
    n = model.n_state
    networks = []
    for i, name in enumerate(model.control_names):
        sizes = [n, units, units, 1]
        networks.append({
            'name': name, 'hidden': 'tanh', 'output': 'tanh',
            'bounds': (model.control_lower[i], model.control_upper[i]),
            'weights': [rng.normal(0, 0.5, (a, b)) for a, b in zip(sizes[:-1], sizes[1:])],
            'biases': [np.zeros(b) for b in sizes[1:]],
            'input_mean': np.zeros(n), 'input_std': np.ones(n),
            'output_mean': 0.5 * (model.control_lower[i] + model.control_upper[i]),
            'output_std': 0.5 * (model.control_upper[i] - model.control_lower[i]), 'output_scale': 1.0})
    return save_policy(path, problem=problem, state_columns=model.state_names, networks=networks,
                       metadata={'note': 'random test weights'})


def start_module(module: str, params: dict, *, domain_id: int, log: Path) -> subprocess.Popen:
    """Start ``python -m module --ros-args -p k:=v ...`` with its output in ``log``."""
    with open(log, 'wb') as out:
        return subprocess.Popen(node_command(module, params), stdout=out, stderr=subprocess.STDOUT,
                                env=ros_env(domain_id), cwd=ROOT)


@contextlib.contextmanager
def probe_node(*, domain_id: int, name: str):
    """A node of the test process on its own context in ``domain_id``, with its single-threaded executor:
    ``(node, executor)``; torn down on the way out."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node(name, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


@contextlib.contextmanager
def policy_probe(*, domain_id: int, name: str):
    """A node in the test process that publishes states and collects (arrival time, control) pairs, matched
    with the dnn_node under test before it is handed over."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    with probe_node(domain_id=domain_id, name=name) as (node, executor):
        qos = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)
        arrivals = []
        node.create_subscription(JointState, '/lander/control', lambda m: arrivals.append((time.monotonic(), m)), qos)
        publisher = node.create_publisher(JointState, '/lander/state', qos)
        spin_until_matched(executor, node, publisher=publisher, input_topic='/lander/control', timeout_s=15.0)
        time.sleep(0.3)
        yield publisher, executor, arrivals


def spin_until_matched(executor, node, *, publisher, input_topic: str, timeout_s: float) -> None:
    """Spin until ``publisher`` has a subscriber and ``input_topic`` a publisher, or ``timeout_s`` [s]."""
    spin_for(executor, timeout_s,
             until=lambda: publisher.get_subscription_count() >= 1 and node.count_publishers(input_topic) >= 1)


def spin_for(executor, seconds: float, until=lambda: False) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end and not until():
        executor.spin_once(timeout_sec=0.01)
