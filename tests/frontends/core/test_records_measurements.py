"""Records and measurements reject malformed values at construction, naming the field."""

import numpy as np
import pytest

from vtloc.frontends.core.errors import InputError, MeasurementError
from vtloc.frontends.core.measurements import CamPose, Heading, Tactile
from vtloc.frontends.core.records import CameraFrame, GelSightFrame, RobotState


def test_camera_frame_checks_image_and_depth():
    rgb = np.zeros((4, 6, 3), np.uint8)
    f = CameraFrame(10, "rgbd", rgb, np.array([[0, 1000, 2, 3, 4, 5]] * 4, np.uint16))
    assert np.isnan(f.depth_m[0, 0]) and f.depth_m[0, 1] == pytest.approx(1.0)
    with pytest.raises(InputError, match="uint8"):
        CameraFrame(10, "rgbd", rgb.astype(np.float32))
    with pytest.raises(InputError, match="depth"):
        CameraFrame(10, "rgbd", rgb, np.zeros((3, 6), np.uint16))
    with pytest.raises(InputError, match="stamp_ns"):
        CameraFrame(1.5, "rgbd", rgb)
    with pytest.raises(InputError, match=r"empty|HxWx3"):
        GelSightFrame(0, np.zeros((0, 0, 3), np.uint8))


def test_robot_state_rejects_nan_pose():
    T = np.eye(4)
    T[0, 3] = np.nan
    with pytest.raises(InputError, match="world_T_hand"):
        RobotState(0, T)


def test_heading_validates_only_when_valid():
    h = Heading.invalid(0, 1, "wide", "paper", "no motion")
    assert not h.valid and h.reason == "no motion"
    with pytest.raises(MeasurementError, match="cov_px2"):
        Heading(0, 1, "wide", [1.0, 2.0], [[1.0, 0.5], [0.0, 1.0]], True, "improved")
    with pytest.raises(MeasurementError, match="poe_px"):
        Heading(0, 1, "wide", [np.nan, 2.0], np.eye(2), True, "improved")


def test_cam_pose_rejects_nan_and_asymmetric_covariance():
    cov = np.eye(6) * 1e-6
    CamPose(0, "rgbd", np.eye(4), cov, 1.0, 0.9, True, "improved")
    bad = cov.copy()
    bad[0, 1] = 1e-3
    with pytest.raises(MeasurementError, match="not symmetric"):
        CamPose(0, "rgbd", np.eye(4), bad, 1.0, 0.9, True, "improved")
    nan_pose = np.eye(4)
    nan_pose[1, 3] = np.nan
    with pytest.raises(MeasurementError, match="non-finite"):
        CamPose(0, "rgbd", nan_pose, cov, 1.0, 0.9, True, "improved")
    with pytest.raises(MeasurementError, match=r"positive semi-definite|singular"):
        CamPose(0, "rgbd", np.eye(4), -cov, 1.0, 0.9, True, "improved")


def test_tactile_rank_and_quality():
    info = np.diag([1e4, 1e4, 0.0, 0.0, 0.0, 1e6])  # flat patch: two tilts and the distance
    t = Tactile(0, np.eye(4), info, "flat", 12.0, 0.01, "improved")
    assert t.rank == 3 and t.valid
    with pytest.raises(MeasurementError, match="quality"):
        Tactile(0, np.eye(4), info, "bumpy", 12.0, 0.01, "improved")
    none = Tactile(0, np.full((4, 4), np.nan), np.zeros((6, 6)), "no_contact", 0.0, np.nan, "improved",
                   reason="image equals background")
    assert not none.valid and none.rank == 0
