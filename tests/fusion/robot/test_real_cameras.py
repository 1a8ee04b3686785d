"""`vtloc run --cameras usb:...` end to end: video files stand in for the USB cameras and the GelSight Mini.

The whole real-camera path runs without hardware: OpenCV sources on their reader threads (each file read
at its own frame rate, stamped on arrival), frames put in stamp order with the robot states of the real
ur-rtde client against the controller simulator, logged, and fed to the pipeline. The videos hold frames
rendered at the approach start, so nothing here scores accuracy: that is the sim end-to-end test's job.
"""

import json
import subprocess
import sys

import numpy as np
import pytest

from vtloc.frontends.core.poses import to_rtde, vertical_hand_pose
from vtloc.frontends.core.rig import load_rig
from vtloc.fusion.log.reader import LogReader
from vtloc.sim.ur.controller import ControllerSim
from vtloc.sim.world.scenario import load_scenario
from vtloc.sim.world.world import SimWorld

cv2 = pytest.importorskip("cv2")
pytest.importorskip("rtde_control")

VTLOC = [sys.executable, "-m", "vtloc.fusion.cli.main"]
APPROACH_M = 0.1
FPS = 10   # a slow "camera": fewer frames for the loaded test machine to log


def _write_video(path, frame_rgb, n):
    h, w = frame_rgb.shape[:2]
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (w, h))
    assert out.isOpened()
    bgr = cv2.cvtColor(frame_rgb, cv2.COLOR_RGB2BGR)
    for _ in range(n):
        out.write(bgr)
    out.release()


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    """Videos of the rig's two cameras at the approach start, and of the GelSight's no-contact image."""
    d = tmp_path_factory.mktemp("videos")
    with SimWorld(load_scenario("paper"), load_rig(), "box_cutter", seed=0) as world:
        goal = np.array(world.initial_goal, dtype=np.float64)
        goal[2] = 0.004   # the touch descent then meets the table clearance after a few steps
        start = vertical_hand_pose(goal + np.array([0.0, 0.0, APPROACH_M]))
        paths = {}
        for name, synth in world._cameras.items():
            paths[name] = d / f"{name}.avi"
            _write_video(paths[name], synth.render(world.camera_pose(name, start), 1).rgb, 4 * FPS)
        paths["gelsight"] = d / "gelsight.avi"
        _write_video(paths["gelsight"], world._gelsight_sim().background(1).image, 20 * FPS)
    return goal, start, paths


def test_usb_video_sources_are_synced_logged_and_estimated(videos, tmp_path):
    goal, start, paths = videos
    out, run_json = tmp_path / "usb.mcap", tmp_path / "usb.json"
    spec = "usb:" + ",".join(f"{name}={path}" for name, path in paths.items())
    with ControllerSim("127.0.2.7", start_pose6=to_rtde(start), play_deg=0.0, seed=0) as sim:
        r = subprocess.run([*VTLOC, "run", "--robot", sim.address, "--cameras", spec,
                            "--goal", ",".join(f"{v:.6f}" for v in goal), "--waypoints", "3",
                            "--approach-height", str(APPROACH_M), "--out", str(out), "--json", str(run_json)],
                           capture_output=True, text=True, timeout=600)
        moves = [c for c in sim.command_log() if c["command"] == "moveL"]
    assert r.returncode == 0, r.stderr[-3000:]
    assert len(moves) > 1 + 3   # start, waypoints, then the guarded touch steps (no contact in the video)
    run = json.loads(run_json.read_text())
    assert not run["touched"]
    readers = run["loop"]["readers"]
    assert set(readers) == {"rgbd", "wide", "gelsight"}
    assert all(v["received"] > 0 and v["dropped_wrong_size"] == 0 for v in readers.values())

    records = list(LogReader(out).records())
    states = [x.stamp_ns for x in records if type(x).__name__ == "RobotState"]
    frames = [x for x in records if type(x).__name__ == "CameraFrame"]
    gel = [x for x in records if type(x).__name__ == "GelSightFrame"]
    assert {f.camera_id for f in frames} == {"rgbd", "wide"} and gel
    # every frame the readers delivered is in the log (less those a full reader buffer dropped: the loop
    # does not drain while the pipeline finishes), and the pipeline saw each of them
    assert len(frames) == sum(readers[c]["received"] - readers[c]["overflow"] for c in ("rgbd", "wide"))
    assert len(gel) == readers["gelsight"]["received"] - readers["gelsight"]["overflow"]
    assert run["diagnostics"]["counts"]["frames"] == len(frames)
    assert run["diagnostics"]["counts"]["gelsight_frames"] == len(gel)
    # stamped on arrival (no two frames of one camera share a stamp) and placed among the robot states
    for cam in ("rgbd", "wide"):
        stamps = [f.stamp_ns for f in frames if f.camera_id == cam]
        assert np.all(np.diff(stamps) > 0)
    # the readers start before the robot connects; frames keep coming during the session
    assert sum(f.stamp_ns > states[0] for f in frames) > 0
    assert run["loop"]["late_records"] <= 2   # a frame queued just after a drain (see state_buffer.StampOrder)


def test_camera_specs_are_checked_against_the_rig():
    from vtloc.frontends.core.errors import ConfigError
    from vtloc.fusion.robot.sources import open_cameras

    rig = load_rig()
    with pytest.raises(ConfigError, match=r"no \['nope'\] in rig"):
        open_cameras("usb:nope=0", rig)
    with pytest.raises(ConfigError, match="not NAME=DEVICE"):
        open_cameras("usb:wide", rig)
    with pytest.raises(ConfigError, match="no camera of rig"):
        open_cameras("usb", rig)           # the shipped rig names no devices
    with pytest.raises(ConfigError, match="expected sim, usb"):
        open_cameras("firewire:wide=0", rig)
