"""Camera sources read video files as RGB with arrival stamps; states interpolate at frame stamps."""

import numpy as np
import pytest

from vtloc.frontends import poses
from vtloc.frontends.records import RobotState
from vtloc.fusion.camera_drivers import CameraUnavailable, GelSightMini, RealSenseSource, UsbCamera, UvcSource
from vtloc.fusion.sync import StateBuffer

cv2 = pytest.importorskip("cv2")


def _write_video(path, frames_bgr):
    h, w = frames_bgr[0].shape[:2]
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (w, h))
    assert out.isOpened()
    for f in frames_bgr:
        out.write(f)
    out.release()


def test_video_file_frames_are_rgb_and_stamped(tmp_path):
    bgr = np.zeros((48, 64, 3), np.uint8)
    bgr[..., 0] = 200  # blue in BGR
    path = tmp_path / "cam.avi"
    _write_video(path, [bgr] * 3)
    ticks = iter(range(1000, 100000, 1000))
    cam = UsbCamera("wide", UvcSource(str(path), width=64, height=48, clock=lambda: next(ticks)))
    frames = [cam.read() for _ in range(4)]
    assert frames[3] is None  # end of file
    assert [f.stamp_ns for f in frames[:3]] == [1000, 2000, 3000]
    rgb = frames[0].rgb
    assert rgb[..., 2].mean() > 150 and rgb[..., 0].mean() < 50  # converted to RGB once


def test_wrong_size_frames_are_dropped_and_counted(tmp_path):
    path = tmp_path / "gel.avi"
    _write_video(path, [np.zeros((48, 64, 3), np.uint8)] * 2)
    src = UvcSource(str(path), width=640, height=480)
    gel = GelSightMini(src)
    assert gel.read() is None and src.dropped == 1


def test_missing_camera_and_missing_realsense_are_clear_errors(tmp_path):
    with pytest.raises(CameraUnavailable, match="cannot open"):
        UvcSource(str(tmp_path / "none.avi"))
    try:
        import pyrealsense2  # noqa: F401
    except ImportError:
        with pytest.raises(CameraUnavailable, match=r"vtloc\[realsense\]"):
            RealSenseSource()


def test_state_buffer_interpolates_and_refuses_gaps():
    buf = StateBuffer(max_gap_ns=100)
    A = poses.make_pose(t=[0, 0, 1])
    B = poses.make_pose(poses.rotvec_to_matrix([0, 0, 0.2]), [0, 0, 0.9])
    buf.add(RobotState(100, A))
    buf.add(RobotState(200, B))
    buf.add(RobotState(150, A))  # out of order: dropped
    assert buf.out_of_order == 1
    mid = buf.pose_at(150)
    assert mid[2, 3] == pytest.approx(0.95)
    assert poses.pose_error(A, mid)[1] == pytest.approx(0.1)
    assert buf.pose_at(50) is None and buf.pose_at(250) is None
    buf.add(RobotState(1000, A))
    assert buf.pose_at(500) is None  # a gap wider than max_gap_ns
