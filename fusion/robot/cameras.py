"""Real camera sources for the online session.

- ``UvcSource``: OpenCV ``VideoCapture`` for USB cameras and the GelSight Mini (a UVC device); it also
  reads a video file, which the tests use.
- ``RealSenseSource``: a D400-series RGB-D camera through pyrealsense2 (the optional ``realsense`` extra).
  The L515 is unsupported since librealsense 2.54.
Frames are stamped on arrival with the host clock (integer ns) and converted from BGR to RGB here, once.
A frame of the wrong size is dropped with a warning and counted, never passed on.

``FrameReader`` reads one camera on its own thread, so frames are stamped when they arrive whatever the
session is doing; the session drains them at each poll. A video file is read at its own frame rate
(``realtime``), so it stands in for a live camera in tests.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

import numpy as np

from vtloc.frontends.core.errors import InputError, VtlocError
from vtloc.frontends.core.records import CameraFrame, GelSightFrame

log = logging.getLogger(__name__)


class CameraUnavailable(VtlocError):
    """A camera cannot be opened (absent device, missing driver package)."""


class UvcSource:
    """A UVC camera (index or device path) or a video file, yielding RGB frames of one expected size."""

    def __init__(self, device: int | str, *, width: int | None = None, height: int | None = None,
                 clock: Callable[[], int] = time.time_ns, realtime: bool = False):
        import cv2

        self._cv2 = cv2
        self.device = device
        self.cap = cv2.VideoCapture(device)
        if not self.cap.isOpened():
            raise CameraUnavailable(f"cannot open camera or video {device!r}")
        self.is_file = isinstance(device, str) and Path(device).is_file()
        self.at_end = False   # a video file was read to its end
        # a file read in real time: one frame per period of its frame rate, like a live camera
        fps = self.cap.get(cv2.CAP_PROP_FPS) if realtime and self.is_file else 0.0
        self._period_s = 1.0 / fps if fps and fps > 0 else 0.0
        self._next_t = None
        if width and height and isinstance(device, int):
            self.cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
            self.cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        self.expected = (height, width) if width and height else None
        self.clock = clock
        self.dropped = 0

    def read_rgb(self) -> tuple[int, np.ndarray] | None:
        """(stamp_ns, RGB image) of the next frame; None at the end of a file or on a dropped frame."""
        if self._period_s:
            now = time.monotonic()
            self._next_t = now if self._next_t is None else self._next_t + self._period_s
            if self._next_t > now:
                time.sleep(self._next_t - now)
        ok, bgr = self.cap.read()
        stamp_ns = self.clock()
        if not ok or bgr is None:
            self.at_end = self.is_file
            return None
        if self.expected is not None and bgr.shape[:2] != self.expected:
            self.dropped += 1
            log.warning("camera %r: dropped a %dx%d frame (expected %dx%d)", self.device, bgr.shape[1],
                        bgr.shape[0], self.expected[1], self.expected[0])
            return None
        return stamp_ns, self._cv2.cvtColor(bgr, self._cv2.COLOR_BGR2RGB)

    def close(self) -> None:
        self.cap.release()


class UsbCamera:
    """A hand camera as ``CameraFrame`` records."""

    def __init__(self, camera_id: str, source: UvcSource):
        self.camera_id = camera_id
        self.source = source

    def read(self) -> CameraFrame | None:
        got = self.source.read_rgb()
        return None if got is None else CameraFrame(got[0], self.camera_id, got[1])


class GelSightMini:
    """A GelSight Mini (UVC) as ``GelSightFrame`` records."""

    def __init__(self, source: UvcSource):
        self.source = source

    def read(self) -> GelSightFrame | None:
        got = self.source.read_rgb()
        return None if got is None else GelSightFrame(got[0], got[1])


class RealSenseSource:
    """A D400-series RealSense: aligned colour and depth as ``CameraFrame`` records (depth in mm)."""

    def __init__(self, camera_id: str = "rgbd", width: int = 640, height: int = 480, fps: int = 30,
                 clock: Callable[[], int] = time.time_ns):
        try:
            import pyrealsense2 as rs
        except ImportError as exc:
            raise CameraUnavailable(
                "the RealSense camera needs pyrealsense2: pip install 'vtloc[realsense]' "
                "(D400 series; the L515 is unsupported since librealsense 2.54)"
            ) from exc
        self._rs = rs
        self.camera_id = camera_id
        self.clock = clock
        self.pipeline = rs.pipeline()
        cfg = rs.config()
        cfg.enable_stream(rs.stream.color, width, height, rs.format.rgb8, fps)
        cfg.enable_stream(rs.stream.depth, width, height, rs.format.z16, fps)
        try:
            profile = self.pipeline.start(cfg)
        except RuntimeError as exc:
            raise CameraUnavailable(f"cannot start the RealSense camera: {exc}") from exc
        self.depth_scale_m = profile.get_device().first_depth_sensor().get_depth_scale()
        self.align = rs.align(rs.stream.color)

    def read(self, timeout_ms: int = 1000) -> CameraFrame | None:
        try:
            frames = self.align.process(self.pipeline.wait_for_frames(timeout_ms))
        except RuntimeError:
            return None
        stamp_ns = self.clock()
        color, depth = frames.get_color_frame(), frames.get_depth_frame()
        if not color or not depth:
            return None
        rgb = np.asanyarray(color.get_data()).copy()
        depth_mm = np.round(np.asanyarray(depth.get_data()) * (self.depth_scale_m * 1000.0))
        try:
            return CameraFrame(stamp_ns, self.camera_id, rgb, np.clip(depth_mm, 0, 65535).astype(np.uint16))
        except InputError as exc:
            log.warning("RealSense frame dropped: %s", exc)
            return None

    def close(self) -> None:
        self.pipeline.stop()


class FrameReader:
    """One camera (``UsbCamera``, ``GelSightMini``, ``RealSenseSource``) read on its own thread.

    ``drain()`` returns the records that arrived since the last call, oldest first. The buffer is bounded:
    when the session does not drain in time the oldest frames are dropped and counted. A live source that
    keeps failing (``max_failures`` reads in a row) or a video file at its end stops the thread.
    """

    def __init__(self, name: str, camera, kind: str = "camera", maxlen: int = 300, max_failures: int = 100):
        self.name, self.camera, self.kind = name, camera, kind
        self._frames: deque = deque(maxlen=maxlen)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.received = self.overflow = 0
        self.ended = ""
        self.max_failures = max_failures
        self._thread = threading.Thread(target=self._run, name=f"vtloc-camera-{name}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        failures = 0
        source = getattr(self.camera, "source", None)
        while not self._stop.is_set():
            try:
                record = self.camera.read()
            except Exception as exc:  # a camera error ends this reader, not the session
                log.exception("camera %s failed", self.name)
                self.ended = f"error: {exc}"
                return
            if record is None:
                if source is not None and getattr(source, "at_end", False):
                    self.ended = "end of file"
                    return
                failures += 1
                if failures >= self.max_failures:
                    log.error("camera %s: %d reads in a row failed; reader stopped", self.name, failures)
                    self.ended = f"{failures} failed reads"
                    return
                continue
            failures = 0
            with self._lock:
                if len(self._frames) == self._frames.maxlen:
                    self.overflow += 1
                self._frames.append(record)
                self.received += 1

    def drain(self) -> list:
        with self._lock:
            out = list(self._frames)
            self._frames.clear()
        return out

    def stats(self) -> dict:
        source = getattr(self.camera, "source", None)
        return {"kind": self.kind, "received": self.received, "overflow": self.overflow,
                "dropped_wrong_size": getattr(source, "dropped", 0), "ended": self.ended}

    def stop(self) -> None:
        """No more frames: the thread ends after its current read (what it read stays to be drained)."""
        self._stop.set()
        self._thread.join(timeout=2.0)

    def close(self) -> None:
        self.stop()
        closer = getattr(self.camera, "close", None) or getattr(getattr(self.camera, "source", None), "close", None)
        if closer is not None:
            closer()
