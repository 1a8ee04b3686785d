"""The real ur-rtde client against the controller simulator on loopback."""

import os
import signal
import threading
import time

import numpy as np
import pytest

from vtloc.frontends.core import poses
from vtloc.frontends.core.errors import ConnectionLostError, ProtectiveStopError, SafetyError
from vtloc.frontends.core.rig import SafetyConfig
from vtloc.fusion.robot.driver import RobotDriver
from vtloc.fusion.robot.safety import Interrupted, StopGuard
from vtloc.sim.ur.controller import ControllerSim

pytest.importorskip("rtde_receive")

LIMITS = SafetyConfig(workspace_min_m=(-0.8, -0.8, 0.0), workspace_max_m=(0.8, 0.8, 1.4), max_speed_mps=0.25,
                      max_accel_mps2=1.0)
START = (0.1, -0.4, 1.0, np.pi, 0.0, 0.0)


@pytest.fixture
def controller(request):
    # Each test gets its own loopback address, so tests can run in parallel.
    index = abs(hash(request.node.name)) % 200 + 20
    sim = ControllerSim(f"127.0.0.{index}", start_pose6=START, play_deg=0.3, seed=1).start()
    yield sim
    sim.stop()


def test_rejects_non_loopback_address():
    with pytest.raises(ValueError, match="loopback"):
        ControllerSim("10.0.0.5")


def test_reads_kinematic_pose_and_not_the_play(controller):
    with RobotDriver(controller.address, LIMITS, dry_run=True) as drv:
        state = drv.read_state()
        assert np.abs(state.world_T_hand - poses.from_rtde(START)).max() < 1e-9
        assert state.joints_rad.shape == (6,)
        true = controller.true_pose()
        _, ang = poses.pose_distance_m_rad(true, state.world_T_hand)
        assert 0 < np.rad2deg(ang) < 3.0  # play rotates the true pose only


def test_move_linear_reaches_target(controller):
    target = poses.from_rtde((0.1, -0.4, 0.97, np.pi, 0.0, 0.0))
    with RobotDriver(controller.address, LIMITS) as drv:
        drv.move_linear(target, 0.1, 0.5, asynchronous=False)
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline:
            if np.linalg.norm(drv.read_state().world_T_hand[:3, 3] - target[:3, 3]) < 1e-6:
                break
            time.sleep(0.02)
        assert np.linalg.norm(drv.read_state().world_T_hand[:3, 3] - target[:3, 3]) < 1e-6
    moves = controller.motion_commands()
    assert [m["command"] for m in moves] == ["moveL"]
    assert moves[0]["args"][:3] == pytest.approx(target[:3, 3].tolist())


@pytest.mark.parametrize(
    "target, speed, match",
    [
        ((0.1, -0.4, 1.6, np.pi, 0, 0), 0.1, "outside the workspace box"),
        ((0.1, -0.4, -0.1, np.pi, 0, 0), 0.1, "outside the workspace box"),
        ((0.1, -0.4, 0.9, np.pi, 0, 0), 0.5, "speed 0.5"),
    ],
)
def test_unsafe_commands_are_refused_before_sending(controller, target, speed, match):
    with RobotDriver(controller.address, LIMITS) as drv:
        with pytest.raises(SafetyError, match=match):
            drv.move_linear(poses.from_rtde(target), speed, 0.5)
    assert controller.motion_commands() == []


def test_dry_run_sends_no_motion(controller):
    with RobotDriver(controller.address, LIMITS, dry_run=True) as drv:
        drv.move_linear(poses.from_rtde((0.1, -0.4, 0.9, np.pi, 0, 0)), 0.1, 0.5)
        drv.read_state()
    assert controller.command_log() == []


def test_killed_controller_is_a_lost_connection_within_3_s(controller):
    with RobotDriver(controller.address, LIMITS, dry_run=True) as drv:
        drv.read_state()
        controller.kill()
        t0 = time.monotonic()
        with pytest.raises(ConnectionLostError, match=controller.address):
            while time.monotonic() - t0 < 5:
                drv.read_state()
                time.sleep(0.01)
        assert time.monotonic() - t0 < 3.0


def test_stream_stop_is_detected_as_stale(controller):
    with RobotDriver(controller.address, LIMITS, dry_run=True, stale_after_s=0.3) as drv:
        drv.read_state()
        controller.inject("stream_stop")
        t0 = time.monotonic()
        with pytest.raises(ConnectionLostError, match=r"stale|lost"):
            while time.monotonic() - t0 < 5:
                drv.read_state()
                time.sleep(0.01)


def test_protective_stop_triggers_stopl_and_a_clean_exit(controller):
    flushed, stops = [], []
    with RobotDriver(controller.address, LIMITS) as drv:
        real_stop = drv.stop
        drv.stop = lambda: (stops.append(True), real_stop())
        drv.move_linear(poses.from_rtde((0.1, -0.4, 0.8, np.pi, 0, 0)), 0.05, 0.5)
        controller.inject("protective_stop")
        with pytest.raises(ProtectiveStopError, match="protective stop"):
            with StopGuard(drv.stop, lambda: flushed.append(True)):
                for _ in range(200):
                    drv.read_state()
                    time.sleep(0.01)
        # ur-rtde itself declines to send stopL to a protective-stopped controller; the driver asked for it
        # and the arm is not moving
        assert stops == [True] and flushed == [True]
        z0 = controller.reported_pose()[2, 3]
        time.sleep(0.1)
        assert controller.reported_pose()[2, 3] == z0 < 1.0


def test_sigint_sends_stopl_and_flushes(controller):
    flushed = []
    with RobotDriver(controller.address, LIMITS) as drv:
        drv.move_linear(poses.from_rtde((0.1, -0.4, 0.8, np.pi, 0, 0)), 0.05, 0.5)
        threading.Timer(0.3, os.kill, args=(os.getpid(), signal.SIGINT)).start()
        with pytest.raises(Interrupted, match="SIGINT"):
            with StopGuard(drv.stop, lambda: flushed.append(True)):
                for _ in range(500):
                    drv.read_state()
                    time.sleep(0.01)
    assert flushed == [True]
    commands = [c["command"] for c in controller.command_log()]
    assert commands[0] == "moveL" and "stopL" in commands


def test_stop_guard_deadline_ends_a_process_whose_stop_blocks():
    """A stop that never returns (a client call on a dead socket) cannot keep the process alive: the
    guard's watchdog ends it with exit 1 at the deadline and one line naming the cause, no stack dump."""
    import subprocess
    import sys

    script = (
        "import logging, time\n"
        "from vtloc.fusion.robot.safety import StopGuard\n"
        "logging.basicConfig()\n"
        "with StopGuard(lambda: time.sleep(60), lambda: None, exit_deadline_s=0.5):\n"
        "    raise RuntimeError('connection to 127.0.0.9 lost')\n"
    )
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=30)
    assert r.returncode == 1
    assert time.monotonic() - t0 < 20.0     # the 60 s stop did not run out (interpreter start-up included)
    assert r.stderr.strip().splitlines() == ["vtloc: online session: connection to 127.0.0.9 lost; "
                                             "stopping took too long"]
