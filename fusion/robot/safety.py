"""Safety limits and the stop guard for the online session.

Every command is checked here before anything is sent: a refused command raises ``SafetyError`` naming
the value and the limit. ``StopGuard`` makes every way out of the online session (exception, Ctrl-C,
SIGTERM, lost connection, protective stop) stop the arm first, then flush the log.
"""

from __future__ import annotations

import faulthandler
import logging
import signal
from collections.abc import Callable

import numpy as np

from vtloc.frontends.core.errors import SafetyError
from vtloc.frontends.core.rig import SafetyConfig
from vtloc.frontends.gelsight.reconstruct import departure_dn

log = logging.getLogger(__name__)


def check_target(world_T_hand: np.ndarray, limits: SafetyConfig) -> None:
    """Refuse a TCP target outside the workspace box or below the table clearance."""
    p = np.asarray(world_T_hand, dtype=np.float64)[:3, 3]
    if not np.all(np.isfinite(p)):
        raise SafetyError(f"target position {p.tolist()} is not finite")
    lo, hi = np.asarray(limits.workspace_min_m), np.asarray(limits.workspace_max_m)
    for axis, value, a, b in zip("xyz", p, lo, hi):
        if not a <= value <= b:
            raise SafetyError(
                f"target {axis} = {value:.4f} m lies outside the workspace box [{a:.3f}, {b:.3f}] m"
            )
    floor = limits.table_z_m + limits.min_table_clearance_m
    if p[2] < floor:
        raise SafetyError(f"target z = {p[2]:.4f} m is below the table clearance {floor:.4f} m")


def check_motion(speed_mps: float, accel_mps2: float, limits: SafetyConfig) -> None:
    """Refuse a speed or acceleration above the caps (or a non-positive one)."""
    if not 0 < speed_mps <= limits.max_speed_mps:
        raise SafetyError(f"speed {speed_mps} m/s is outside (0, {limits.max_speed_mps}] m/s")
    if not 0 < accel_mps2 <= limits.max_accel_mps2:
        raise SafetyError(f"acceleration {accel_mps2} m/s² is outside (0, {limits.max_accel_mps2}] m/s²")


class ContactMonitor:
    """Contact = the GelSight image departs from its background, or the TCP force exceeds the threshold."""

    def __init__(self, background_rgb: np.ndarray | None, *, image_threshold: float = 6.0,
                 force_threshold_n: float = 15.0):
        self.background = None if background_rgb is None else background_rgb.astype(np.float32)
        self.image_threshold = image_threshold
        self.force_threshold_n = force_threshold_n

    def image_departure(self, image_rgb: np.ndarray) -> float:
        """Mean absolute colour change (0–255 scale) over the most changed 5 % of pixels."""
        if self.background is None:
            return 0.0
        if image_rgb.shape != self.background.shape:
            raise SafetyError(
                f"GelSight frame {image_rgb.shape} does not match its background {self.background.shape}"
            )
        return departure_dn(image_rgb, self.background)

    def in_contact(self, image_rgb: np.ndarray | None = None, force_n: np.ndarray | None = None) -> bool:
        if image_rgb is not None and self.image_departure(image_rgb) > self.image_threshold:
            return True
        if force_n is not None and np.linalg.norm(np.asarray(force_n, dtype=np.float64)[:3]) > self.force_threshold_n:
            return True
        return False


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived during the online session."""


class StopGuard:
    """Context manager: on any way out, call ``stop_motion`` first, then ``flush``; re-raise the cause.

    Inside the guard SIGINT and SIGTERM raise ``Interrupted`` in the main thread, so a Ctrl-C or a kill
    takes the same path as an exception. The previous handlers are restored on exit.

    When the way out is an error, the cause is logged first and, with ``exit_deadline_s`` (for a process
    that is about to end: the CLI), a watchdog is armed: if stopping, flushing and the caller's cleanup
    have not ended the process ``exit_deadline_s`` later (a client call blocked on
    a dead socket, possibly holding the GIL), faulthandler dumps every thread's stack and exits with 1.
    It runs in C, so a blocked interpreter cannot hold it up.
    """

    def __init__(self, stop_motion: Callable[[], None], flush: Callable[[], None],
                 exit_deadline_s: float | None = None):
        self.stop_motion = stop_motion
        self.flush = flush
        self.exit_deadline_s = exit_deadline_s
        self._previous: dict[int, object] = {}

    def _handler(self, signum, _frame):
        raise Interrupted(f"received {signal.Signals(signum).name}")

    def __enter__(self) -> StopGuard:
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._previous[sig] = signal.signal(sig, self._handler)
            except ValueError:  # not the main thread: signals stay with the caller
                pass
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc is not None:
            log.error("online session stopping: %s", exc)
            if self.exit_deadline_s is not None:
                # Not cancelled on this path: the process is on its way out, the caller's cleanup included.
                faulthandler.dump_traceback_later(self.exit_deadline_s, exit=True)
        try:
            try:
                self.stop_motion()
            except Exception:
                log.exception("stopping the arm failed")
            try:
                self.flush()
            except Exception:
                log.exception("flushing the log failed")
        finally:
            for sig, prev in self._previous.items():
                signal.signal(sig, prev)
        return False
