"""Safety limits and the stop guard for the online session.

Every command is checked here before anything is sent: a refused command raises ``SafetyError`` naming
the value and the limit. ``StopGuard`` makes every way out of the online session (exception, Ctrl-C,
SIGTERM, lost connection, protective stop) stop the arm first, then flush the log.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from vtloc.frontends.core import interrupts
from vtloc.frontends.core.errors import Interrupted, SafetyError
from vtloc.frontends.core.rig import SafetyConfig
from vtloc.frontends.gelsight.reconstruct import departure_dn
from vtloc.fusion.robot.watchdog import ExitDeadline

__all__ = ["ContactMonitor", "Interrupted", "StopGuard", "check_motion", "check_target"]

log = logging.getLogger(__name__)


def check_target(world_T_hand: np.ndarray, limits: SafetyConfig) -> None:
    """Refuse a TCP target outside the workspace box or below the table clearance."""
    p = np.asarray(world_T_hand, dtype=np.float64)[:3, 3]
    if not np.all(np.isfinite(p)):
        raise SafetyError(f"target position {p.tolist()} is not finite")
    lo, hi = np.asarray(limits.workspace_min_m), np.asarray(limits.workspace_max_m)
    floor = limits.table_z_m + limits.min_table_clearance_m
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.isfinite(floor)):
        raise SafetyError("the safety limits are not finite: every target is refused")   # never a check off
    for axis, value, a, b in zip("xyz", p, lo, hi):
        if not a <= value <= b:
            raise SafetyError(
                f"target {axis} = {value:.4f} m lies outside the workspace box [{a:.3f}, {b:.3f}] m"
            )
    if p[2] < floor:
        raise SafetyError(f"target z = {p[2]:.4f} m is below the table clearance {floor:.4f} m")


def check_motion(speed_mps: float, accel_mps2: float, limits: SafetyConfig) -> None:
    """Refuse a speed or acceleration above the caps (or a non-positive one; NaN fails every comparison)."""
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


def exit_code(cause: BaseException) -> int:
    """The process's exit code for a way out: 128 + the signal for ``Interrupted`` (130, 143), else 1."""
    if isinstance(cause, Interrupted):
        return 128 + cause.signum
    return 130 if isinstance(cause, KeyboardInterrupt) else 1


def _exit_now(cause: BaseException) -> None:
    """The default end at the exit deadline: the cause on stderr, and the cause's exit code."""
    import os

    os.write(2, f"vtloc: online session: {cause}; stopping took too long\n".encode(errors="replace"))
    os._exit(exit_code(cause))


class StopGuard:
    """Context manager: on any way out, call ``stop_motion`` first, then ``flush``; re-raise the cause.

    Inside the guard SIGINT and SIGTERM raise ``Interrupted`` in the main thread (held while a log write
    is under way: ``interrupts.deferred``), so a Ctrl-C or a kill takes the same path as an exception. The
    previous handlers are restored on exit. ``cause`` is the exception the guard is leaving on (None on a
    normal exit), for ``flush`` to record.

    With ``exit_deadline_s`` (for a process that is about to end: the command line), an ``ExitDeadline`` is
    armed when the way out is an error: if stopping, flushing and the caller's cleanup have not ended the
    process that much later (a client call blocked on a dead socket), ``on_deadline(cause)`` ends it (by
    default: one line on stderr and the cause's exit code). It is never cancelled on that path: the caller
    is on its way out.
    """

    def __init__(self, stop_motion: Callable[[], None], flush: Callable[[], None],
                 exit_deadline_s: float | None = None, on_deadline: Callable[[BaseException], None] | None = None):
        self.stop_motion = stop_motion
        self.flush = flush
        self.exit_deadline_s = exit_deadline_s
        self.on_deadline = on_deadline or _exit_now
        self.cause: BaseException | None = None
        self._signals = interrupts.handle_signals()

    def __enter__(self) -> StopGuard:
        self._signals.__enter__()
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        self.cause = exc
        if exc is not None:
            log.info("online session stopping: %s", exc)     # the caller reports the cause (one line)
            if self.exit_deadline_s is not None:
                ExitDeadline(self.exit_deadline_s, self.on_deadline).arm(exc)
        try:
            with interrupts.deferred():          # a second Ctrl-C does not cut the stop or the flush short
                try:
                    self.stop_motion()
                except Exception:
                    log.exception("stopping the arm failed")
                try:
                    self.flush()
                except Exception as flush_error:
                    log.error("flushing the log failed: %s", flush_error)
        except Interrupted:
            if exc is None:                      # a signal during the final flush: now it is the way out
                raise
            # already on the way out: the first cause is the one to report
        finally:
            self._signals.__exit__(None, None, None)
        return False
