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
import signal
import sys
import time
from contextlib import contextmanager
from typing import Callable, Iterator

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

EXECUTOR_ENV = 'LANDER_EXECUTOR'
EXECUTORS = ('events', 'single')
DRAIN_EMPTY_SPINS = 4  # spins in a row that took nothing before :func:`drain` calls a node idle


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


@contextmanager
def attached(node: Node) -> Iterator[Executor]:
    """A fresh executor (``make_executor``) with ``node`` added, removed again at the end of the block.

    Spin a node that must go on after a first spin ends (the recorder's drain after a stop) on one executor
    throughout, so that the events the events executor has queued as messages arrived are run by the same executor
    (a precaution: in one experiment, a fresh executor after a burst of 800 took every message too)."""
    executor = make_executor()
    executor.add_node(node)
    try:
        yield executor
    finally:
        executor.remove_node(node)


def spin_until(node: Node, done: Callable[[], bool] = lambda: False, *, timeout_sec: float = 0.1,
               executor: Executor | None = None) -> None:
    """Run ``node``'s callbacks until ``done()`` or the context's shutdown (e.g. SIGINT), on ``executor`` (one that
    has ``node``, see ``attached``) or on a fresh one for this spin."""
    if executor is None:
        with attached(node) as executor:
            spin_until(node, done, timeout_sec=timeout_sec, executor=executor)
        return
    while rclpy.ok() and not done():
        executor.spin_once(timeout_sec=timeout_sec)


def run_node(*, name: str, make_node: Callable[[], Node], args: list[str] | None = None,
             startup_errors: tuple[type[Exception], ...] = (ValueError,), startup_status: int = 2,
             interrupted_status: int = 0, done: Callable[[Node], bool] | None = None,
             exit_status: Callable[[Node], int] | None = None,
             on_exit: Callable[[Node], None] | None = None) -> int:
    """A node's ``main``: init, build the node, spin it until ``done(node)`` or SIGINT, tear down; the exit status.

    A ``startup_errors`` exception from ``make_node`` is printed as '``name``: cannot start: ...' and gives
    ``startup_status``; a SIGINT gives ``interrupted_status``, also one that arrives while ``make_node`` runs (the
    context it shuts down makes the constructor fail); a finished spin ``exit_status(node)`` (default 0).
    ``on_exit(node)`` runs before the node is destroyed, however the spin ended."""
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        try:
            node = make_node()
        except (KeyboardInterrupt, ExternalShutdownException):
            raise
        except Exception as error:
            if rclpy.ok() and not isinstance(error, startup_errors):
                raise
            if rclpy.ok():
                print(f'{name}: cannot start: {error}', file=sys.stderr)
                code = startup_status
            else:  # shut down (SIGINT) while starting: whatever the constructor raised on the way out
                print(f'{name}: interrupted while starting', file=sys.stderr)
                code = interrupted_status
        else:
            spin_until(node, (lambda: done(node)) if done is not None else (lambda: False))
            code = exit_status(node) if exit_status is not None else 0
    except (KeyboardInterrupt, ExternalShutdownException):
        code = interrupted_status
    finally:
        if node is not None:
            if on_exit is not None:
                on_exit(node)
            node.destroy_node()
        rclpy.try_shutdown()
    return code


class StopRequest:
    """Set by the first SIGINT or SIGTERM while :meth:`installed`; a second one raises ``KeyboardInterrupt``.

    For a node that must do work after it is told to stop (the recorder writes what was already delivered to it):
    rclpy's own handlers shut the context down at the signal, after which nothing more can be taken."""

    def __init__(self) -> None:
        self.signal: int | None = None

    def is_set(self) -> bool:
        return self.signal is not None

    def _on_signal(self, signum, frame) -> None:
        if self.signal is not None:
            raise KeyboardInterrupt(f'signal {signum} while stopping')
        self.signal = signum

    @contextmanager
    def installed(self) -> Iterator['StopRequest']:
        previous = {signum: signal.signal(signum, self._on_signal) for signum in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield self
        finally:
            for signum, handler in previous.items():
                signal.signal(signum, handler)


def drain(node: Node, progress: Callable[[], int], *, idle_s: float, limit_s: float,
          executor: Executor | None = None) -> tuple[str, float]:
    """Run ``node``'s callbacks until ``progress()`` (a count of work done, e.g. messages written) has not changed for
    ``idle_s`` [s] of wall time, or for at most ``limit_s`` [s]: what was delivered before a stop is handled.

    Idle also needs the executor to have come back empty-handed ``DRAIN_EMPTY_SPINS`` times in a row: on a loaded
    machine the process can be descheduled for longer than ``idle_s`` between two ready messages, and wall time alone
    would then close the file with messages still waiting to be taken. ``executor``: the one the node was spun on
    before (``attached``), so that the events it has queued are run. Returns how it ended, 'idle' or 'limit', and
    the wall time [s] it took."""
    start = last_change = time.monotonic()
    last = progress()
    empty_spins = 0

    def settled() -> bool:
        nonlocal last, last_change, empty_spins
        now, count = time.monotonic(), progress()
        if count != last:
            last, last_change, empty_spins = count, now, 0
        else:
            empty_spins += 1
        idle = now - last_change >= idle_s and empty_spins > DRAIN_EMPTY_SPINS
        return idle or now - start >= limit_s

    spin_until(node, settled, timeout_sec=min(0.02, idle_s / 4), executor=executor)
    elapsed = time.monotonic() - start
    return ('limit' if elapsed >= limit_s else 'idle'), elapsed
