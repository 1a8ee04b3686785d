"""SIGINT and SIGTERM as an ``Interrupted`` exception, never raised inside a write.

``handle_signals()`` makes both signals raise ``errors.Interrupted`` in the main thread (Python's own
SIGINT handler raises a bare ``KeyboardInterrupt``, and SIGTERM would kill the process without any
cleanup). Code that must not be cut in the middle, such as appending one message to a log, runs inside
``deferred()``: a signal that arrives there is held and raised when the outermost ``deferred`` block ends,
so an interrupted log is never left with half a record.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from vtloc.frontends.core.errors import Interrupted

SIGNALS = (signal.SIGINT, signal.SIGTERM)

_depth = 0                       # deferred() nesting in the main thread
_pending: Interrupted | None = None


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def deliver(signum: int) -> None:
    """Raise ``Interrupted(signum)`` now, or at the end of the current ``deferred`` block."""
    global _pending
    exc = Interrupted(signum)
    if _depth > 0:
        if _pending is None:
            _pending = exc
        return
    raise exc


def _handler(signum, _frame) -> None:
    deliver(signum)


@contextmanager
def deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM (as ``Interrupted``) until the block ends. A no-op off the main thread,
    where signals are never delivered."""
    global _depth, _pending
    if not _in_main_thread():
        yield
        return
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        if _depth == 0 and _pending is not None:
            exc, _pending = _pending, None
            raise exc


def pending() -> Interrupted | None:
    """The signal held by an enclosing ``deferred`` block, if one came."""
    return _pending


@contextmanager
def handle_signals() -> Iterator[None]:
    """Inside the block, SIGINT and SIGTERM raise ``Interrupted`` (main thread only; elsewhere nothing
    changes). The previous handlers come back afterwards."""
    if not _in_main_thread():
        yield
        return
    previous = {}
    for sig in SIGNALS:
        try:
            previous[sig] = signal.signal(sig, _handler)
        except (ValueError, OSError):
            pass
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
