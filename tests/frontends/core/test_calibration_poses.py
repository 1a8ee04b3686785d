"""The hand-eye view planner: every camera sees the board, the orientations turn about two axes, the
positions stay compact, and a plan that cannot see the board is refused."""

import numpy as np
import pytest

from vtloc.frontends.core.calibration_poses import ViewPlan, plan_board_views, visible_share
from vtloc.frontends.core.charuco import BoardSpec
from vtloc.frontends.core.errors import ConfigError
from vtloc.frontends.core.poses import make_pose, matrix_to_rotvec

SPEC = BoardSpec.parse("charuco:9x7,30,22,DICT_4X4_50")


def _board():
    R = np.diag([1.0, -1.0, -1.0])
    return make_pose(R, np.array([0.5, 0.0, 0.003]) - R @ SPEC.center_m)


def test_views_see_the_board_turn_about_two_axes_and_stay_compact(rig):
    board = _board()
    plan = ViewPlan(count=20)
    poses = plan_board_views(board, SPEC.size_m, SPEC.corners_m(), rig, plan, seed=3)
    assert len(poses) == 20
    corners = (board @ np.c_[SPEC.corners_m(), np.ones(48)].T).T[:, :3]
    for T in poses:
        for cam in rig.cameras:
            assert visible_share(T @ cam.hand_T_cam.matrix(), cam, corners) >= plan.min_visible
    mean = poses[0][:3, :3]
    turns = np.array([matrix_to_rotvec(mean.T @ T[:3, :3]) for T in poses])
    spread = np.linalg.svd(turns - turns.mean(axis=0), compute_uv=False) / np.sqrt(len(poses))
    assert np.degrees(spread[1]) > 5.0                       # two independent axes of rotation
    positions = np.array([T[:3, 3] for T in poses])
    assert np.ptp(positions[:, :2], axis=0).max() < 0.12      # compact: the tilts turn about a near pivot
    heights = positions[:, 2] - 0.003
    assert heights.min() > plan.distance_m[0] - 0.02 and heights.max() < plan.distance_m[1] + 0.01
    again = plan_board_views(board, SPEC.size_m, SPEC.corners_m(), rig, plan, seed=3)
    np.testing.assert_array_equal(np.array(poses), np.array(again))   # seeded


def test_a_plan_that_cannot_see_the_board_is_refused(rig):
    with pytest.raises(ConfigError, match="no pose 1 found in which every camera"):
        plan_board_views(_board(), SPEC.size_m, SPEC.corners_m(), rig, ViewPlan(count=3, distance_m=(0.05, 0.06)))
    with pytest.raises(ConfigError, match=r"views\.distance_m"):
        ViewPlan(distance_m=(0.4, 0.2))
