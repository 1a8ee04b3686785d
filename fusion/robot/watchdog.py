"""Watchdogs that end the online session's process when its own way out cannot.

A ur-rtde call on a dead or frozen controller can block without raising. Two timers keep the process's
promise to end within seconds all the same:

- ``ExitDeadline``: armed when the session stops on an error or a signal; if stopping, flushing and the
  caller's cleanup have not ended the process ``deadline_s`` later, ``on_deadline(cause)`` runs on the
  watchdog thread (the command line prints its one line and exits with the cause's code);
- ``Heartbeat``: while the control loop runs, each poll pushes a deadline forward; a loop that does not
  come back in ``stall_s`` is stuck in a call, and ``on_stall(error)`` runs (it stops the arm, finishes
  the log and exits).

Both are Python threads, which run while the main thread waits in a client call (ur-rtde releases the
GIL there). In case something holds the GIL, faulthandler's C timer is armed ``BACKSTOP_S`` later as a
last resort: it exits 1, and writes its thread dump only when debug logging is on (``-vv``), never as a
stack dump on an ordinary terminal.
"""

from __future__ import annotations

import faulthandler
import logging
import os
import threading
import time
from collections.abc import Callable

log = logging.getLogger(__name__)

BACKSTOP_S = 1.5
_devnull = None     # kept open: faulthandler may write to it at any time


def _dump_file():
    """Where faulthandler writes if it ever fires: stderr under ``-vv``, else nowhere."""
    global _devnull
    import sys

    if logging.getLogger("vtloc").isEnabledFor(logging.DEBUG) and sys.stderr is not None:
        return sys.stderr
    if _devnull is None:
        _devnull = open(os.devnull, "w")
    return _devnull


def arm_backstop(after_s: float) -> None:
    """faulthandler's last-resort exit (code 1) ``after_s`` from now; re-arming replaces the previous one."""
    faulthandler.dump_traceback_later(after_s, exit=True, file=_dump_file())


def cancel_backstop() -> None:
    faulthandler.cancel_dump_traceback_later()


class ExitDeadline:
    """Call ``on_deadline(cause)`` on a daemon thread ``deadline_s`` after ``arm`` unless ``cancel`` came."""

    def __init__(self, deadline_s: float, on_deadline: Callable[[BaseException], None]):
        self.deadline_s = float(deadline_s)
        self.on_deadline = on_deadline
        self._cancelled = threading.Event()

    def arm(self, cause: BaseException) -> None:
        def watch():
            if not self._cancelled.wait(self.deadline_s):
                self.on_deadline(cause)

        threading.Thread(target=watch, name="vtloc-exit-deadline", daemon=True).start()
        arm_backstop(self.deadline_s + BACKSTOP_S)

    def cancel(self) -> None:
        self._cancelled.set()
        cancel_backstop()


class Heartbeat:
    """``beat()`` from the control loop; ``on_stall()`` once if no beat comes for ``stall_s``."""

    def __init__(self, stall_s: float, on_stall: Callable[[], None], check_every_s: float = 0.25):
        self.stall_s = float(stall_s)
        self.on_stall = on_stall
        self._last = time.monotonic()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, args=(check_every_s,), name="vtloc-heartbeat",
                                        daemon=True)
        self._thread.start()

    def beat(self) -> None:
        self._last = time.monotonic()
        arm_backstop(self.stall_s + BACKSTOP_S)

    def _watch(self, every_s: float) -> None:
        while not self._stop.wait(every_s):
            if time.monotonic() - self._last > self.stall_s:
                self._stop.set()
                log.debug("the control loop has not come back for %.1f s", self.stall_s)
                self.on_stall()
                return

    def stop(self) -> None:
        self._stop.set()
        cancel_backstop()
