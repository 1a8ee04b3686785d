"""`vtloc run` end to end through the real ur-rtde client against the controller simulator."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from vtloc.frontends.core.poses import pose_distance_m_rad, to_rtde, vertical_hand_pose
from vtloc.frontends.core.rig import load_rig
from vtloc.fusion.log.reader import LogReader
from vtloc.sim.ur.controller import ControllerSim
from vtloc.sim.world.scenario import load_scenario
from vtloc.sim.world.world import SimWorld

pytest.importorskip("rtde_control")

VTLOC = [sys.executable, "-m", "vtloc.fusion.cli.main"]
APPROACH_M = 0.25          # the safety tests only need the arm moving
E2E_APPROACH_M, E2E_WAYPOINTS = 0.5, 12   # the acceptance run: enough views for the fused figures


def _start_pose(approach_m: float = APPROACH_M):
    world = SimWorld(load_scenario("paper"), load_rig(), "box_cutter", seed=0, render_cameras=False)
    return to_rtde(vertical_hand_pose(world.initial_goal + np.array([0.0, 0.0, approach_m])))


def _run_args(address, out, *extra, approach_m: float = APPROACH_M, waypoints: int = 6):
    return [*VTLOC, "run", "--robot", address, "--cameras", "sim", "--waypoints", str(waypoints),
            "--approach-height", str(approach_m), "--out", str(out), *extra]


def _start_moving(controller, out):
    """Start `vtloc run` and return once the simulator has received its first motion command."""
    proc = subprocess.Popen(_run_args(controller.address, out), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.monotonic() + 300
    while not controller.motion_commands() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
    if not controller.motion_commands():
        proc.kill()
        pytest.fail(f"the run never started moving: {proc.communicate()[1][-2000:]}")
    time.sleep(1.0)
    return proc


@pytest.fixture
def controller(request):
    index = abs(hash(request.node.name)) % 200 + 20
    sim = ControllerSim(f"127.0.1.{index}", start_pose6=_start_pose(), play_deg=0.1, seed=2).start()
    yield sim
    sim.stop()


@pytest.mark.slow
def test_end_to_end_approach_corrects_touches_and_replays_to_the_same_pose(tmp_path):
    """The acceptance run: approach with corrections, a touch, the fused error against the simulator's
    truth, and a batch replay of the log that lands on the live estimate (0.5 mm, 0.3 deg)."""
    out, run_json, replay_json = tmp_path / "run.mcap", tmp_path / "run.json", tmp_path / "replay.json"
    # the design study's wrist play (0.3 deg, a little above the paper scenario's calibrated 0.25), which is
    # also the estimator's default for a real robot
    with ControllerSim("127.0.0.2", start_pose6=_start_pose(E2E_APPROACH_M), play_deg=0.3, seed=2) as sim:
        r = subprocess.run(_run_args(sim.address, out, "--json", str(run_json), approach_m=E2E_APPROACH_M,
                                     waypoints=E2E_WAYPOINTS), capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, r.stderr[-3000:]
        moves = [c for c in sim.command_log() if c["command"] == "moveL"]
    run = json.loads(run_json.read_text())
    assert run["touched"] and run["waypoints_done"] == E2E_WAYPOINTS
    assert len(run["goal_history"]) >= 2                      # at least one correction moved the goal
    assert len(moves) > 1 + E2E_WAYPOINTS + 2                 # start, waypoints, touch steps, press, lift
    touches = run["diagnostics"]["touches"]
    assert touches and touches[-1]["decisions"]["fused"]["accepted"], (touches and touches[-1]["decisions"]["fused"],
                                                                       run["goal_history"], run["error"])
    # the fused-servo figures of the fusion issue: median <= 1 mm, max <= 3 mm. One run is held to the max
    # (the online loop's frame rate, and so its result, varies with the machine's load); over controller
    # seeds 0-4 this approach gave 0.25, 0.80, 0.77, 1.03 and 0.41 mm
    assert run["error"]["trans_mm"] <= 3.0, run["error"]
    print(f"end-to-end fused error {run['error']['trans_mm']:.2f} mm, {run['error']['rot_deg']:.2f} deg; "
          f"loop {run['loop']['loop_hz']:.1f} Hz")
    r = subprocess.run([*VTLOC, "replay", str(out), "--batch", "--out", str(tmp_path / "replay.mcap"),
                        "--json", str(replay_json)], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    replay = json.loads(replay_json.read_text())
    assert replay["diagnostics"]["counts"] == run["diagnostics"]["counts"]   # the same records, all of them
    dt, da = pose_distance_m_rad(np.asarray(run["world_T_obj"]), np.asarray(replay["world_T_obj"]))
    assert 1e3 * dt <= 0.5 and np.degrees(da) <= 0.3, (1e3 * dt, np.degrees(da))


def test_dry_run_estimates_and_sends_no_motion(controller, tmp_path):
    out = tmp_path / "dry.mcap"
    r = subprocess.run(_run_args(controller.address, out, "--dry-run"), capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert controller.motion_commands() == []
    reader = LogReader(out)
    assert any(t.startswith("/robot/state") for t in reader.topics())
    assert any(t.startswith("/cam/") for t in reader.topics())


def test_killed_controller_ends_the_run_non_zero_with_a_readable_log(controller, tmp_path):
    out = tmp_path / "killed.mcap"
    proc = _start_moving(controller, out)
    try:
        controller.kill()
        t_kill = time.monotonic()
        _, stderr = proc.communicate(timeout=60)
        elapsed = time.monotonic() - t_kill
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1
    assert "lost" in stderr and controller.address in stderr
    assert elapsed < 3.0 + 2.0  # 3 s to notice, plus process teardown on a loaded machine
    reader = LogReader(out)
    states = [r for r in reader.records() if type(r).__name__ == "RobotState"]
    assert len(states) >= 1 and not reader.truncated


def test_sigint_stops_the_arm_and_flushes_the_log(controller, tmp_path):
    out = tmp_path / "sigint.mcap"
    proc = _start_moving(controller, out)
    try:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0
    assert "stopL" in [c["command"] for c in controller.command_log()]
    reader = LogReader(out)
    assert not reader.truncated and reader.message_count > 0
    assert os.path.getsize(out) > 0
