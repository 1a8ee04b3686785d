"""The online session's watchdogs: a control loop that stops beating is reported once; a beating one
never is; an exit deadline that is cancelled stays quiet."""

from __future__ import annotations

import threading
import time

import pytest

from vtloc.fusion.robot import watchdog
from vtloc.fusion.robot.watchdog import ExitDeadline, Heartbeat

pytestmark = pytest.mark.reliability


@pytest.fixture(autouse=True)
def no_backstop(monkeypatch):
    """faulthandler's last-resort exit would end the test process itself: only the Python timers here."""
    monkeypatch.setattr(watchdog, "arm_backstop", lambda after_s: None)


def test_a_stalled_loop_is_reported_once_and_a_beating_one_never():
    stalls = []
    fired = threading.Event()
    heart = Heartbeat(0.2, lambda: (stalls.append(time.monotonic()), fired.set()), check_every_s=0.02)
    try:
        t_end = time.monotonic() + 0.6
        while time.monotonic() < t_end:       # beating: no stall
            heart.beat()
            time.sleep(0.01)
        assert stalls == []
        assert fired.wait(30.0)                # silence: one stall report
        time.sleep(0.3)
        assert len(stalls) == 1
    finally:
        heart.stop()


def test_an_exit_deadline_calls_back_with_the_cause_unless_cancelled():
    got = []
    done = threading.Event()
    deadline = ExitDeadline(0.1, lambda cause: (got.append(cause), done.set()))
    cause = RuntimeError("stuck")
    deadline.arm(cause)
    assert done.wait(30.0) and got == [cause]
    deadline.cancel()
    quiet = ExitDeadline(0.1, lambda cause: got.append(cause))
    quiet.arm(cause)
    quiet.cancel()
    time.sleep(0.3)
    assert got == [cause]
