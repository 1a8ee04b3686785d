"""The one record set that every source (sim, MCAP replay, robot) produces.

Images are RGB uint8. Depth is uint16 millimetres with 0 meaning invalid, exactly as it is logged, so a
log round trip is lossless. Poses are 4×4 float64 arrays; stamps are integer nanoseconds.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np

from vtloc.frontends.core.errors import InputError


def _check_stamp(stamp_ns) -> int:
    if isinstance(stamp_ns, bool) or not isinstance(stamp_ns, (int, np.integer)):
        raise InputError(f"stamp_ns must be an integer number of nanoseconds, got {stamp_ns!r}")
    if stamp_ns < 0:
        raise InputError(f"stamp_ns must be non-negative, got {stamp_ns}")
    return int(stamp_ns)


def _check_rgb(img, what: str) -> np.ndarray:
    arr = np.asarray(img)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8 or arr.size == 0:
        raise InputError(f"{what}: expected an HxWx3 uint8 RGB image, got {arr.dtype} {arr.shape}")
    return arr


def _check_pose(T, what: str) -> np.ndarray:
    arr = np.asarray(T, dtype=np.float64)
    if arr.shape != (4, 4) or not np.all(np.isfinite(arr)):
        raise InputError(f"{what}: expected a finite 4x4 pose, got shape {arr.shape}")
    return arr


def decode_compressed_rgb(data: bytes) -> np.ndarray | None:
    """A JPEG or PNG as HxWx3 uint8 RGB, or None when OpenCV cannot decode it."""
    import cv2

    buf = np.frombuffer(data, dtype=np.uint8)
    bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR) if buf.size else None
    return None if bgr is None else cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


class EncodedRGB:
    """A compressed (JPEG or PNG) RGB image, decoded on first use and then kept.

    A replay reads every frame of a log, but its frontends use about a quarter of them (headings every
    2 cm, edges every 3 cm): decoding only those saves most of the reader's time. ``shape_hw`` is what the
    file's header claims; the decoded image must match it. Thread-safe: a frame may be first used on a
    heading worker and on the pipeline thread at once.
    """

    __slots__ = ("_array", "_error", "_lock", "data", "shape", "what")

    def __init__(self, data: bytes, shape_hw: tuple[int, int], what: str):
        h, w = (int(v) for v in shape_hw)
        if h <= 0 or w <= 0:
            raise InputError(f"{what}: the compressed image claims {w}x{h} pixels")
        self.data, self.shape, self.what = bytes(data), (h, w, 3), what
        self._lock = threading.Lock()
        self._array: np.ndarray | None = None
        self._error: str | None = None

    @property
    def failed(self) -> bool:
        """True once a decode was tried and failed (False before any decode)."""
        return self._error is not None

    def decode(self) -> np.ndarray:
        """The RGB pixels; InputError (the same one on every call) when the image cannot be decoded."""
        with self._lock:
            if self._array is None and self._error is None:
                rgb = decode_compressed_rgb(self.data)
                if rgb is None:
                    self._error = f"{self.what}: undecodable compressed image ({len(self.data)} bytes)"
                elif rgb.shape != self.shape:
                    self._error = (f"{self.what}: decoded to {rgb.shape[1]}x{rgb.shape[0]}, its header claims "
                                   f"{self.shape[1]}x{self.shape[0]}")
                else:
                    self._array = rgb
            if self._error is not None:
                raise InputError(self._error)
            return self._array


@dataclass
class CameraFrame:
    """One camera frame. ``rgb`` may be given as an ``EncodedRGB``: it is then decoded when first read
    (InputError if it cannot be), and ``shape`` is known without decoding."""

    stamp_ns: int
    camera_id: str
    rgb: np.ndarray                      # HxWx3 uint8 (a property, see below)
    depth_mm: np.ndarray | None = None   # HxW uint16, 0 = invalid

    def __post_init__(self):
        self.stamp_ns = _check_stamp(self.stamp_ns)
        if not isinstance(self._rgb, EncodedRGB):
            self._rgb = _check_rgb(self._rgb, f"camera {self.camera_id} frame")
        if self.depth_mm is not None:
            d = np.asarray(self.depth_mm)
            if d.dtype != np.uint16 or d.shape != self.shape[:2]:
                raise InputError(
                    f"camera {self.camera_id} depth: expected uint16 {self.shape[:2]}, got {d.dtype} {d.shape}"
                )
            self.depth_mm = d

    @property
    def shape(self) -> tuple[int, ...]:
        """The RGB image's shape (H, W, 3), without decoding it."""
        return self._rgb.shape

    @property
    def compressed(self) -> bytes | None:
        """The compressed colour image (JPEG or PNG) while it has not been decoded yet, else None."""
        return self._rgb.data if isinstance(self._rgb, EncodedRGB) else None

    @property
    def undecodable(self) -> bool:
        """True when the colour image was compressed and its decode (already tried) failed."""
        return isinstance(self._rgb, EncodedRGB) and self._rgb.failed

    @property
    def depth_m(self) -> np.ndarray | None:
        """Depth in metres as float32, NaN where invalid."""
        if self.depth_mm is None:
            return None
        d = self.depth_mm.astype(np.float32) / 1000.0
        d[self.depth_mm == 0] = np.nan
        return d


def _frame_rgb(frame: CameraFrame) -> np.ndarray:
    value = frame._rgb
    if isinstance(value, EncodedRGB):
        value = value.decode()
        frame._rgb = value
    return value


def _set_frame_rgb(frame: CameraFrame, value) -> None:
    frame._rgb = value


# Set after the dataclass is built, so that ``rgb`` stays an ordinary constructor field.
CameraFrame.rgb = property(_frame_rgb, _set_frame_rgb, doc="HxWx3 uint8 RGB, decoded on first read if encoded")


@dataclass
class GelSightFrame:
    stamp_ns: int
    image: np.ndarray                    # HxWx3 uint8 RGB, the raw tactile image
    sensor_id: str = "gelsight"

    def __post_init__(self):
        self.stamp_ns = _check_stamp(self.stamp_ns)
        self.image = _check_rgb(self.image, "GelSight frame")


@dataclass
class RobotState:
    stamp_ns: int
    world_T_hand: np.ndarray             # 4x4, forward kinematics (the TCP pose the controller reports)
    joints_rad: np.ndarray = field(default_factory=lambda: np.zeros(6))

    def __post_init__(self):
        self.stamp_ns = _check_stamp(self.stamp_ns)
        self.world_T_hand = _check_pose(self.world_T_hand, "robot state world_T_hand")
        q = np.asarray(self.joints_rad, dtype=np.float64)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise InputError(f"robot state joints_rad: expected 6 finite values, got {q.shape}")
        self.joints_rad = q


@dataclass
class GroundTruth:
    """Sim only: what really happened at ``stamp_ns``."""

    stamp_ns: int
    world_T_obj: np.ndarray
    world_T_hand: np.ndarray             # the true hand pose, including wrist play
    in_contact: bool = False

    def __post_init__(self):
        self.stamp_ns = _check_stamp(self.stamp_ns)
        self.world_T_obj = _check_pose(self.world_T_obj, "ground truth world_T_obj")
        self.world_T_hand = _check_pose(self.world_T_hand, "ground truth world_T_hand")
        self.in_contact = bool(self.in_contact)


@dataclass
class GelSightTruth:
    """Sim only: the true contact geometry behind a GelSight frame, in the gel image grid."""

    stamp_ns: int
    depth_mm: np.ndarray                 # HxW float32, gel indentation depth (0 outside contact)
    normals: np.ndarray                  # HxWx3 float32, unit normals in the gel frame
    mask: np.ndarray                     # HxW bool, in contact

    def __post_init__(self):
        self.stamp_ns = _check_stamp(self.stamp_ns)
        h, w = np.asarray(self.depth_mm).shape[:2]
        if np.asarray(self.normals).shape != (h, w, 3) or np.asarray(self.mask).shape != (h, w):
            raise InputError("GelSight truth: depth, normals and mask must share one HxW grid")


Record = CameraFrame | GelSightFrame | RobotState | GroundTruth | GelSightTruth
