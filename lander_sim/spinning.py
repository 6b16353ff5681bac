"""How the nodes spin: rclpy's events executor where this rclpy has it, else the single-threaded one.

The events executor dispatches each ready message, timer or service request from its own event queue, in C++,
instead of building and scanning a wait set in Python for every callback: a lockstep tick wakes the three
processes five times (state, control and the recorder's copies), so that overhead is most of a tick's CPU on a
small machine. Only its ``spin_once`` is used: it returns after the ready callbacks or ``timeout_sec``, and a SIGINT
(rclpy's handler shuts the context down) ends the loop with ``KeyboardInterrupt`` or ``ExternalShutdownException``,
as with ``rclpy.spin``. (Its ``spin()`` in the Jazzy wheel (rclpy 7.1) ran no callback and ignored SIGINT here.)

``LANDER_EXECUTOR=single`` in the environment picks the single-threaded executor (for comparisons).
"""
from __future__ import annotations

import os
from typing import Callable

import rclpy
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node

EXECUTOR_ENV = 'LANDER_EXECUTOR'
EXECUTORS = ('events', 'single')


def executor_kind() -> str:
    """'events' (the default where rclpy has it) or 'single', from ``LANDER_EXECUTOR``.

    :raises ValueError: an unknown ``LANDER_EXECUTOR``.
    """
    kind = os.environ.get(EXECUTOR_ENV, '') or 'events'
    if kind not in EXECUTORS:
        raise ValueError(f'{EXECUTOR_ENV} must be one of {EXECUTORS}, got {kind!r}')
    if kind == 'events':
        try:
            import rclpy.experimental.events_executor  # noqa: F401
        except ImportError:  # pragma: no cover - an rclpy without it
            return 'single'
    return kind


def make_executor(kind: str | None = None) -> Executor:
    """A fresh executor of ``kind`` (default :func:`executor_kind`) on the default context."""
    kind = kind or executor_kind()
    if kind == 'events':
        from rclpy.experimental.events_executor import EventsExecutor
        return EventsExecutor()
    return SingleThreadedExecutor()


def spin_until(node: Node, done: Callable[[], bool] = lambda: False, *, timeout_sec: float = 0.1) -> None:
    """Run ``node``'s callbacks until ``done()`` or the context's shutdown (e.g. SIGINT)."""
    executor = make_executor()
    executor.add_node(node)
    try:
        while rclpy.ok() and not done():
            executor.spin_once(timeout_sec=timeout_sec)
    finally:
        executor.remove_node(node)
