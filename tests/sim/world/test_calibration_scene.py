"""The calibration scenario: the board is rendered where the truth says, the motion holds still at each
view and touches the block's domes, and the log's metadata carries the board and the block."""

import json

import numpy as np
import pytest

from vtloc.frontends.core.poses import inverse, matrix_to_rotvec
from vtloc.frontends.core.records import GelSightTruth, GroundTruth, RobotState
from vtloc.frontends.core.rig import load_rig
from vtloc.fusion.calibrate.board import BoardDetector, solve_view
from vtloc.sim.world.scenario import load_scenario
from vtloc.sim.world.world import SimWorld

EXACT = {"camera_noise__rgb_noise_dn": 0.0, "camera_noise__defocus_blur": False,
         "calibration__views__count": 2, "calibration__touches__count": 1}


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("handeye").with_overrides(**EXACT)


def test_the_board_is_rendered_where_the_truth_puts_it(scenario):
    with SimWorld(scenario, load_rig(), scenario.object, seed=0) as world:
        detector = BoardDetector(scenario.calibration.spec())
        hand = world.cell.true_hand(world.motion.views[0])
        for cam in world.true_rig.cameras:
            frame = world._cameras[cam.name].render(world.camera_pose(cam.name, hand), 0)
            det = detector.detect(frame.rgb, 0, cam.name)
            assert det is not None and len(det.ids) >= 20, cam.name
            view = solve_view(det, detector.corners_m, cam.K, cam.dist_coeffs)
            truth = inverse(world.camera_pose(cam.name, hand)) @ world.world_T_board
            E = inverse(truth) @ view.cam_T_board
            assert 1e3 * np.linalg.norm(E[:3, 3]) < 0.3, cam.name      # the pose of a board 0.3 m away
            assert np.degrees(np.linalg.norm(matrix_to_rotvec(E[:3, :3]))) < 0.05, cam.name
            assert view.rms_px < 0.3, cam.name


def test_the_motion_holds_at_each_view_then_presses_a_dome(scenario):
    with SimWorld(scenario, load_rig(), scenario.object, seed=1, render_cameras=False) as world:
        records = [r for chunk in world.calibration_chunks() for r in chunk]
        meta = world.metadata()["sim"]
        views = world.motion.views
    states = [r for r in records if isinstance(r, RobotState)]
    for T in views:   # the hand stood at each planned view for its hold
        at = [s for s in states if np.allclose(s.world_T_hand, T, atol=1e-12)]
        assert (at[-1].stamp_ns - at[0].stamp_ns) / 1e9 >= scenario.calibration.views.hold_s - 0.01
    touched = [r for r in records if isinstance(r, GelSightTruth) and r.mask.any()]
    assert touched, "the touch never reached a dome"
    deepest = max(float(np.max(t.depth_mm)) for t in touched)
    assert 0.5 < deepest < scenario.calibration.touches.press_mm + 0.5
    assert any(isinstance(r, GroundTruth) and r.in_contact for r in records)
    assert meta["calibration_board"] == "charuco:9x7,30,22,DICT_4X4_50"
    board_T_obj = np.array(json.loads(meta["board_T_obj"]))
    world_T_board = np.array(json.loads(meta["world_T_board"]))
    np.testing.assert_allclose(world_T_board @ board_T_obj, np.array(json.loads(meta["world_T_obj"])), atol=1e-12)
