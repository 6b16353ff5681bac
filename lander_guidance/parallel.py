"""Where batch jobs run: a process pool on this machine, or the workers of an existing Dask cluster.

Both backends take a module-level function and keyword arguments (``submit``), hand back finished futures
(``wait_first``) and their results (``result``). A worker only computes; the submitting process writes
every file, so remote workers need no shared file system. Used by ``lander generate`` (random walks),
``lander aggregate`` (flights and their optimal labels) and the landings of ``lander evaluate``/``report``.

A local worker process exits on its own within ``PARENT_POLL_S`` once the process that started it is gone
(``process_pool``): a job killed with SIGKILL, which cannot shut its pool down, leaves no orphan behind.
"""
from __future__ import annotations

import os
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Callable, Iterable

IN_FLIGHT_PER_WORKER = 2  # tasks submitted per worker process (local) or worker thread (Dask)
CONNECT_TIMEOUT_S = 10.0
PARENT_POLL_S = 0.2  # how often a local worker checks that its parent is alive


def _exit_with_parent(parent: int) -> None:
    while os.getppid() == parent:  # an orphan is adopted by another process: its parent id changes
        time.sleep(PARENT_POLL_S)
    os._exit(1)  # noqa: SLF001 (no clean-up: the parent that would collect the results is gone)


def _start_worker(parent: int, initializer: Callable | None, initargs: tuple) -> None:
    threading.Thread(target=_exit_with_parent, args=(parent,), name='exit-with-parent', daemon=True).start()
    if initializer is not None:
        initializer(*initargs)


def process_pool(*, workers: int, initializer: Callable | None = None, initargs: tuple = ()) -> ProcessPoolExecutor:
    """A pool of ``workers`` local processes, each running ``initializer(*initargs)`` first, that exit by themselves
    when this process dies (even by SIGKILL)."""
    return ProcessPoolExecutor(max_workers=workers, initializer=_start_worker,
                               initargs=(os.getpid(), initializer, tuple(initargs)))


class LocalBackend:
    """A process pool on this machine (``process_pool``: each worker runs ``initializer(*initargs)`` first)."""

    def __init__(self, workers: int, *, initializer: Callable | None = None, initargs: tuple = ()) -> None:
        self.workers = workers
        self.pool = process_pool(workers=workers, initializer=initializer, initargs=initargs)

    def describe(self) -> dict:
        return {'kind': 'local processes', 'workers': self.workers}

    def capacity(self) -> int:
        return IN_FLIGHT_PER_WORKER * self.workers

    def submit(self, function: Callable, **kwargs):
        return self.pool.submit(function, **kwargs)

    def wait_first(self, pending) -> set:
        finished, _ = wait(pending, return_when=FIRST_COMPLETED)
        return set(finished)

    def result(self, future):
        return future.result()

    def cancel(self, pending) -> None:
        for future in pending:  # a task already running finishes in its process; its result is dropped
            future.cancel()

    def close(self, *, failed: bool) -> None:
        self.pool.shutdown(wait=not failed, cancel_futures=True)


class DaskBackend:
    """The workers of an existing Dask cluster, reached through its scheduler."""

    def __init__(self, address: str) -> None:
        try:
            import distributed
        except ImportError as error:  # distributed is pinned in requirements.txt
            raise ValueError('--scheduler needs the distributed package (pip install distributed)') from error
        self.distributed = distributed
        self.address = address
        try:
            self.client = distributed.Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
        except Exception as error:  # a malformed address, a refused or timed-out connection
            detail = str(error) or type(error).__name__
            raise ValueError(f'cannot connect to the Dask scheduler at {address!r} '
                             f'(within {CONNECT_TIMEOUT_S:g} s): {detail}') from error

    def threads(self) -> int:
        return sum(self.client.nthreads().values())

    def describe(self) -> dict:
        return {'kind': 'dask', 'scheduler': self.address, 'threads': self.threads()}

    def capacity(self) -> int:
        # read each time: workers may join or leave; with none yet, a couple of tasks wait for the first one
        return IN_FLIGHT_PER_WORKER * max(1, self.threads())

    def submit(self, function: Callable, **kwargs):
        return self.client.submit(function, pure=False, **kwargs)

    def wait_first(self, pending) -> set:
        with self.client.as_current():  # wait() uses the current client; ours is not the global default
            done, _ = self.distributed.wait(list(pending), return_when='FIRST_COMPLETED')
        return set(done)

    def result(self, future):
        try:
            return future.result()
        except ModuleNotFoundError as error:  # a worker without our package
            raise ValueError(f'a worker of the Dask cluster at {self.address!r} cannot import {error.name!r}: '
                             'every worker needs lander_guidance (the same code) installed') from error

    def cancel(self, pending) -> None:
        if pending:
            self.client.cancel(list(pending))

    def close(self, *, failed: bool) -> None:
        self.client.close()


def run_tasks(*, backend: LocalBackend | DaskBackend, function: Callable, tasks: Iterable[tuple[int, dict]],
              done: Callable[[int, object], None]) -> None:
    """Run ``function(**kwargs)`` for every ``(key, kwargs)`` of ``tasks`` on ``backend``, keeping its capacity busy,
    and call ``done(key, result)`` in this process as each one finishes (in any order); tasks still pending when
    this stops (an error, an interrupt) are cancelled."""
    queue = list(tasks)
    pending: dict = {}
    try:
        while queue or pending:
            while queue and len(pending) < backend.capacity():
                key, kwargs = queue.pop(0)
                pending[backend.submit(function, **kwargs)] = key
            for future in backend.wait_first(pending):
                key = pending.pop(future)
                done(key, backend.result(future))
    finally:
        backend.cancel(list(pending))


def open_backend(*, workers: int | None, scheduler: str | None) -> LocalBackend | DaskBackend:
    """The Dask cluster at ``scheduler`` when given, else ``workers`` local processes (default: all cores);
    ValueError for a scheduler that cannot be reached."""
    if scheduler is not None:
        return DaskBackend(scheduler)
    return LocalBackend(workers or os.cpu_count() or 1)
