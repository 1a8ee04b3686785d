"""``vtloc run --calibration-poses``: through the real ur-rtde client against the controller simulator,
a session recorded at the planned poses, every pose checked against the workspace box before any motion,
and a dry run that sends nothing."""

import subprocess
import sys

import numpy as np
import pytest

from vtloc.frontends.core.poses import to_rtde, vertical_hand_pose
from vtloc.fusion.calibrate.session import still_holds
from vtloc.fusion.log.reader import LogReader
from vtloc.sim.ur.controller import ControllerSim

pytest.importorskip("rtde_control")

VTLOC = [sys.executable, "-m", "vtloc.fusion.cli.main"]


@pytest.fixture(scope="module")
def controller():
    sim = ControllerSim("127.0.1.231", start_pose6=to_rtde(vertical_hand_pose([0.5, 0.0, 0.35])), play_deg=0.0,
                        seed=1).start()
    yield sim
    sim.stop()


def _run(controller, out, *extra):
    return subprocess.run([*VTLOC, "run", "--robot", controller.address, "--cameras", "sim", "--scenario", "handeye",
                           "--hold", "0.3", "--out", str(out), *extra], capture_output=True, text=True, timeout=600)


def test_dry_run_reads_at_every_pose_and_sends_nothing(controller, tmp_path):
    before = len(controller.motion_commands())
    r = _run(controller, tmp_path / "dry.mcap", "--calibration-poses", "3", "--dry-run")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "3 of 3 poses" in r.stdout and "nothing sent" in r.stdout
    assert len(controller.motion_commands()) == before
    reader = LogReader(tmp_path / "dry.mcap")
    assert {"/robot/state", "/cam/rgbd/color", "/cam/wide/color"} <= set(reader.topics())
    assert reader.metadata["session"]["kind"] == "calibration"


def test_a_pose_outside_the_workspace_is_refused_before_any_motion(controller, tmp_path):
    before = len(controller.motion_commands())
    r = _run(controller, tmp_path / "out.mcap", "--calibration-poses", "3", "--board-center", "0.85,0.0,0.0")
    assert r.returncode == 1
    assert "calibration pose 1 of 3: target x = " in r.stderr and "outside the workspace box" in r.stderr
    assert "no motion was sent" in r.stderr
    assert len(controller.motion_commands()) == before
    assert not (tmp_path / "out.mcap").exists()


def test_the_session_moves_to_each_pose_and_holds(controller, tmp_path):
    before = len(controller.motion_commands())
    r = _run(controller, tmp_path / "cal.mcap", "--calibration-poses", "2")
    assert r.returncode == 0, r.stderr[-2000:]
    moves = controller.motion_commands()[before:]
    assert [m["command"] for m in moves] == ["moveL", "moveL"]
    reader = LogReader(tmp_path / "cal.mcap")
    states = [rec for rec in reader.records() if type(rec).__name__ == "RobotState"]
    stamps = np.array([s.stamp_ns for s in states])
    holds = still_holds(stamps, np.array([s.world_T_hand for s in states]), min_hold_s=0.2)
    reached = [np.asarray(m["args"][:3]) for m in moves]
    for target in reached:   # the hand held still at each planned pose
        assert any(np.linalg.norm(h.world_T_hand[:3, 3] - target) < 1e-3 for h in holds)
