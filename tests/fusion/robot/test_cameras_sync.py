"""Camera sources read video files as RGB with arrival stamps; states interpolate at frame stamps."""

import numpy as np
import pytest

from vtloc.frontends.core import poses
from vtloc.frontends.core.records import RobotState
from vtloc.fusion.estimator.state_buffer import StateBuffer
from vtloc.fusion.robot.cameras import CameraUnavailable, GelSightMini, RealSenseSource, UsbCamera, UvcSource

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
    assert poses.pose_distance_m_rad(A, mid)[1] == pytest.approx(0.1)
    assert buf.pose_at(50) is None and buf.pose_at(250) is None
    buf.add(RobotState(1000, A))
    assert buf.pose_at(500) is None  # a gap wider than max_gap_ns


def test_stamp_order_releases_up_to_the_newest_state_in_stamp_order():
    from vtloc.frontends.core.records import CameraFrame
    from vtloc.fusion.estimator.state_buffer import StampOrder

    rgb = np.zeros((4, 4, 3), np.uint8)
    order = StampOrder()
    order.push(CameraFrame(150, "wide", rgb))         # before any state: held
    assert order.release() == []
    order.push(RobotState(200, np.eye(4)))
    order.push(CameraFrame(120, "rgbd", rgb))         # drained after the state, stamped before it
    order.push(CameraFrame(250, "wide", rgb))         # newer than the newest state: waits
    assert [r.stamp_ns for r in order.release()] == [120, 150, 200]
    order.push(RobotState(300, np.eye(4)))
    assert [r.stamp_ns for r in order.release()] == [250, 300]
    order.push(CameraFrame(260, "rgbd", rgb))         # older than what was released: out at once, counted
    order.push(RobotState(310, np.eye(4)))
    assert [r.stamp_ns for r in order.release()] == [260, 310] and order.late == 1
    order.push(CameraFrame(400, "wide", rgb))
    assert [r.stamp_ns for r in order.flush()] == [400]


def test_pipeline_worker_consumes_in_order_and_reraises_its_failure():
    from vtloc.fusion.pipeline.worker import PipelineWorker

    class Recorder:
        def __init__(self):
            self.seen = []

        def consume(self, record):
            if record.stamp_ns == 99:
                raise ValueError("bad record")
            self.seen.append(record.stamp_ns)

    rec = Recorder()
    worker = PipelineWorker(rec)
    for stamp in range(1, 50):
        worker.put(RobotState(stamp, np.eye(4)))
    assert worker.wait(timeout_s=10.0)
    assert rec.seen == list(range(1, 50))
    worker.put(RobotState(99, np.eye(4)))
    with pytest.raises(RuntimeError, match="bad record"):
        worker.wait(timeout_s=10.0)
    worker.close(drain=False)


def test_stamp_order_holds_the_newest_records_back():
    from vtloc.frontends.core.records import CameraFrame
    from vtloc.fusion.estimator.state_buffer import StampOrder

    rgb = np.zeros((4, 4, 3), np.uint8)
    order = StampOrder(holdback_ns=100)
    order.push(RobotState(1000, np.eye(4)))
    order.push(CameraFrame(950, "wide", rgb))
    assert order.release() == []                       # both within 100 ns of the newest state
    order.push(RobotState(1080, np.eye(4)))
    order.push(CameraFrame(990, "rgbd", rgb))          # queued late, still inside the hold-back: in order
    assert [r.stamp_ns for r in order.release()] == [950]
    order.push(RobotState(1200, np.eye(4)))
    assert [r.stamp_ns for r in order.release()] == [990, 1000, 1080] and order.late == 0
