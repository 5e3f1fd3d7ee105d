"""Signals that stop long work (Ctrl-C, SIGTERM, SIGHUP), recorded so that no library can
make one vanish.

While :func:`stopping_on_signals` is in force (:func:`bikepark.experiment.runner.run` and
:func:`bikepark.experiment.tuning.tune` hold it, and so does the command line around
them), each of :data:`STOP_SIGNALS` is recorded and raises ``KeyboardInterrupt`` in the
main thread.

Why the record: a native library may run Python's signal handlers from inside its own
loop and swallow what they raise. CasADi does, during every IPOPT solve: its interrupt
check calls ``PyErr_CheckSignals()`` between iterations, which runs the handler; the
``KeyboardInterrupt`` the handler raises becomes a C++ exception inside IPOPT, which ends
the solve with the status ``NonIpopt_Exception_Thrown`` and clears the Python error. The
process-level handlers (``sigaction``) are untouched; it is the exception that is lost,
and the run would go on as if no signal had come. :func:`check` raises
``KeyboardInterrupt`` again whenever a signal was recorded: the time-optimal planner
calls it after each solve (through :func:`native_call`), the serial executor before each
task, so the work stops within one solve or one task whatever runs inside. A recorded
signal stays recorded until the outermost :func:`stopping_on_signals` ends: once asked to
stop, everything stops.

Outside :func:`stopping_on_signals` nothing is recorded and :func:`check` does nothing
(library callers, and pool workers, which leave the signals to their parent:
:func:`leave_to_parent`).
"""

from __future__ import annotations

import io
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager, redirect_stderr

#: The signals that stop a run or a tune: Ctrl-C, ``kill``'s default, a closed terminal.
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
                     if hasattr(signal, name))

_received: list[int] = []  # the signals recorded since the outermost stopping_on_signals
_depth = 0  # nesting of stopping_on_signals


def _record(signum, frame) -> None:
    _received.append(signum)
    raise KeyboardInterrupt


def received() -> int | None:
    """The first stop signal recorded (its number), or None."""
    return _received[0] if _received else None


def check() -> None:
    """Raise ``KeyboardInterrupt`` if a stop signal was recorded (a caller that a native
    library may have kept from seeing it calls this after the library returns)."""
    if _received:
        raise KeyboardInterrupt


def leave_to_parent() -> None:
    """In a worker process (a pool's, forked while :func:`stopping_on_signals` held):
    Ctrl-C, which the terminal sends to the whole process group, is ignored, SIGTERM and
    SIGHUP end the process as by default, and nothing is recorded. The parent decides
    what a signal stops and stops the workers itself."""
    global _depth
    _depth = 0
    _received.clear()
    for s in STOP_SIGNALS:
        signal.signal(s, signal.SIG_IGN if s == signal.SIGINT else signal.SIG_DFL)


@contextmanager
def native_call() -> Iterator[None]:
    """Around a call into a native library that may swallow a stop signal: then
    :func:`check`. In the main thread (the only one Python runs signal handlers in), what
    the library writes to ``sys.stderr`` meanwhile is held and passed on at the end,
    unless a stop signal came: then it is the library's note of the interrupt it
    swallowed (CasADi's ``WARNING("KeyboardInterruptException")``), and the line the
    interrupted command ends with stays the only one."""
    if threading.current_thread() is not threading.main_thread():
        yield
        check()
        return
    held = io.StringIO()
    try:
        with redirect_stderr(held):
            yield
    finally:
        if not _received and held.getvalue():
            sys.stderr.write(held.getvalue())
    check()


@contextmanager
def stopping_on_signals() -> Iterator[None]:
    """Record :data:`STOP_SIGNALS` and raise ``KeyboardInterrupt`` on each, in the main
    thread (elsewhere, where Python cannot install handlers, nothing changes); the
    previous handlers come back at the end. Nested uses share one record."""
    global _depth
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = [(s, signal.signal(s, _record)) for s in STOP_SIGNALS]
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        for s, handler in previous:
            signal.signal(s, handler)
        if _depth == 0:
            _received.clear()


__all__ = ["STOP_SIGNALS", "check", "leave_to_parent", "native_call", "received",
           "stopping_on_signals"]
