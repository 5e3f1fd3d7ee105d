"""Chunks in this process (:class:`SerialExecutor`) or in a local process pool
(:class:`LocalPoolExecutor`) under any multiprocessing start method (``fork``,
``spawn``, ``forkserver``)."""

from __future__ import annotations

import gc
import os
import signal
import sys

from ... import interrupts
from ...errors import BikeparkError
from ...sim import engines
from .base import WorkerError

#: Environment variable naming the multiprocessing start method (fork, spawn, forkserver).
START_METHOD_ENV = "BIKEPARK_START_METHOD"


class SerialExecutor:
    """Runs chunks one after the other in this process (``--workers 1``)."""

    workers = 1
    start_method = None

    def map_chunks(self, fn, tasks):
        for task in tasks:
            interrupts.check()  # a stop signal a library swallowed in the task before
            yield fn(task, writer=None)


def _die_with_parent(parent: int | None) -> None:
    """Make this worker exit when the parent process dies, however it dies.

    On Linux the kernel sends SIGKILL when the parent exits (``PR_SET_PDEATHSIG``); the
    check of the parent pid right after closes the race where the parent died before
    the call. Elsewhere a watchdog thread polls the parent pid. ``parent`` None (a
    forkserver's worker, whose parent is the server): the signal alone, no check.
    """
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            pr_set_pdeathsig = 1
            libc.prctl(pr_set_pdeathsig, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover (no libc prctl)
            pass
        if parent is not None and os.getppid() != parent:
            os._exit(1)
        return
    if parent is None:  # pragma: no cover (not Linux)
        return
    import threading  # pragma: no cover (not Linux)
    import time

    def watch():  # pragma: no cover
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="bikepark-parent-watchdog").start()


def start_resource_tracker() -> None:
    """Start multiprocessing's resource tracker (the process that unlinks the semaphores
    of spawned workers, started by the ``spawn`` and ``forkserver`` pools and by Dask's
    LocalCluster) with SIGHUP ignored: it ignores SIGINT and SIGTERM itself, but a SIGHUP
    to the process group (a closed terminal) killed it, and the tracker relaunched after
    that printed a ``KeyError`` traceback per semaphore. An ignored signal stays ignored
    across ``exec``."""
    import threading
    from multiprocessing import resource_tracker

    if not hasattr(signal, "SIGHUP") or threading.current_thread() is not \
            threading.main_thread():
        resource_tracker.ensure_running()
        return
    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        resource_tracker.ensure_running()
    finally:
        signal.signal(signal.SIGHUP, previous)


def _worker_init(parent: int | None, warm_engine: str | None = None) -> None:
    _die_with_parent(parent)
    # Ctrl-C goes to the whole foreground process group; only the parent handles it (and
    # a forked worker does not inherit the parent's handlers of SIGTERM and SIGHUP).
    interrupts.leave_to_parent()
    if warm_engine is not None:
        try:
            engines.warm_up(warm_engine)
        except Exception:  # noqa: BLE001 (the first real chunk reports the engine's error)
            pass
    # The worker's long-lived objects (numpy, pyarrow, numba's dispatchers and type
    # caches) move to the permanent generation, so the cyclic collector stops re-scanning
    # them while the worker runs chunks (benchmarks/RESULTS.md). Only in pool workers: the
    # library never freezes its caller's heap.
    gc.collect()
    gc.freeze()


def _noop() -> None:
    return None


def _call(fn, task):
    return fn(task, writer=None)


class LocalPoolExecutor:
    """A local process pool (:class:`concurrent.futures.ProcessPoolExecutor`).

    Parameters
    ----------
    workers : int
        Number of worker processes (>= 1).
    start_method : str, optional
        ``fork``, ``spawn`` or ``forkserver``; default: the environment variable
        :data:`START_METHOD_ENV`, else the platform default.
    warm_engine : str, optional
        Engine the workers load as they start.
    keep_alive : bool
        Keep the workers between calls of :meth:`map_chunks` (until :meth:`close`), for a
        caller that maps many small batches one after the other (the tuner maps one
        generation at a time); by default the pool ends with each call.
    """

    def __init__(self, workers: int = 2, start_method: str | None = None,
                 warm_engine: str | None = None, keep_alive: bool = False):
        import multiprocessing

        if workers < 1:
            raise ValueError(f"workers = {workers} must be >= 1")
        self.workers = workers
        method = start_method or os.environ.get(START_METHOD_ENV) or None
        valid = multiprocessing.get_all_start_methods()
        if method is not None and method not in valid:
            raise BikeparkError(f"start method {method!r} is not one of {', '.join(valid)}")
        self.context = multiprocessing.get_context(method)
        self.start_method = self.context.get_start_method()
        self.warm_engine = warm_engine
        self.keep_alive = keep_alive
        self._pool = None

    def start(self) -> None:
        """Start the workers now, so they load the engine (``warm_engine``) while the
        parent is still checking the run directory."""
        from concurrent.futures import ProcessPoolExecutor

        if self._pool is None:
            if self.start_method != "fork":
                start_resource_tracker()
            # a forkserver's workers are the server's children, not ours: the server
            # exits when we do, and the kernel's signal then reaches them
            parent = None if self.start_method == "forkserver" else os.getpid()
            self._pool = ProcessPoolExecutor(self.workers, mp_context=self.context,
                                             initializer=_worker_init,
                                             initargs=(parent, self.warm_engine))
            for _ in range(self.workers):
                self._pool.submit(_noop)

    def close(self, wait: bool = True) -> None:
        """Stop the workers kept by :meth:`start` or ``keep_alive``: once they are idle, or
        (``wait=False``, after an interrupt) now, killing them in whatever they do."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if wait:
            pool.shutdown(wait=True, cancel_futures=True)
        else:
            _terminate(pool)

    def map_chunks(self, fn, tasks):
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        self.start()
        pool = self._pool
        if not self.keep_alive:
            self._pool = None
        pending = set()
        tasks = iter(tasks)
        window = 2 * self.workers
        try:
            while True:
                while len(pending) < window:
                    task = next(tasks, None)
                    if task is None:
                        break
                    pending.add(pool.submit(_call, fn, task))
                if not pending:
                    break
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in sorted(finished, key=lambda f: f.result().index):
                    yield fut.result()
        except BrokenProcessPool as exc:
            self._pool = None
            _terminate(pool)
            if interrupts.received() is not None:  # SIGTERM to the group killed a worker
                raise KeyboardInterrupt from None
            raise WorkerError(f"a worker process died ({exc}); completed chunks are kept, "
                              "run the same command again to resume") from None
        except BaseException:
            self._pool = None
            _terminate(pool)
            raise
        if not self.keep_alive:
            pool.shutdown(wait=True)


def _terminate(pool) -> None:
    """Stop a ProcessPoolExecutor now: cancel queued work and kill its workers."""
    procs = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5)
