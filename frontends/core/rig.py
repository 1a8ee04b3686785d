"""The rig: cameras and GelSight on the hand, as typed configs.

Loaded from ``configs/rig/*.yaml``. Extrinsics are ``hand_T_<sensor>``; optical frames follow OpenCV
(x right, y down, z forward). Every number is checked at load: finite (``typed_config``), and with the sign
and range that the physics allows. The safety block is checked hardest, since a bad value there would
quietly switch a check off: the workspace box must have a positive volume, the table must lie inside it
with room above, and the speed, acceleration and force caps must be positive and modest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from vtloc.frontends.core import typed_config
from vtloc.frontends.core.calibration_uncertainty import CalibrationUncertainty
from vtloc.frontends.core.errors import ConfigError
from vtloc.frontends.core.poses import make_pose
from vtloc.frontends.core.typed_config import check_number, check_numbers

MAX_IMAGE_SIDE_PX = 16384           # per side; and at most MAX_IMAGE_PIXELS in all
MAX_IMAGE_PIXELS = 8000 * 8000
MAX_MOUNT_OFFSET_M = 2.0            # a sensor mounted farther than this from the flange is a unit mistake
MAX_RATE_HZ = 1000.0
# Safety caps no rig may raise: the UR e-Series' own limits are above these, but an approach to a touch
# needs nothing close to them, and a typo (25 for 0.25) must be refused rather than obeyed.
MAX_TCP_SPEED_MPS = 2.0
MAX_TCP_ACCEL_MPS2 = 20.0
MAX_CONTACT_FORCE_N = 250.0


def _check_image_size(obj) -> None:
    for key in ("width", "height"):
        check_number(obj, key, 1, MAX_IMAGE_SIDE_PX)
    if obj.width * obj.height > MAX_IMAGE_PIXELS:
        raise ValueError(f"width/height: {obj.width}x{obj.height} is over the {MAX_IMAGE_PIXELS:,}-pixel cap")


@dataclass(frozen=True)
class PoseConfig:
    """A rigid transform in YAML: translation in m, then extrinsic x-y-z (roll, pitch, yaw) in degrees."""

    translation_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self):
        check_number(self, "translation_m", -MAX_MOUNT_OFFSET_M, MAX_MOUNT_OFFSET_M)
        check_number(self, "rpy_deg", -360.0, 360.0)

    def matrix(self) -> np.ndarray:
        """The 4×4 transform (a fresh copy: callers may change it)."""
        return self._matrix.copy()

    @cached_property
    def _matrix(self) -> np.ndarray:
        # once per config: the pipeline asks for a camera's mount at every frame (SciPy's Euler conversion
        # is about 20 µs a call)
        R = Rotation.from_euler("xyz", self.rpy_deg, degrees=True).as_matrix()
        return make_pose(R, self.translation_m)


@dataclass(frozen=True)
class CameraConfig:
    """A pinhole camera with OpenCV distortion ``(k1, k2, p1, p2, k3)`` and its mount on the hand."""

    name: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    hand_T_cam: PoseConfig
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    rate_hz: float = 30.0
    has_depth: bool = False
    color_min_range_m: float = 0.15   # closer than this, blur and cropping ruin edges
    depth_min_range_m: float = 0.25   # depth is invalid closer than this
    depth_max_range_m: float = 3.0
    depth_noise_m: float = 0.002
    # the live source of this camera for `vtloc run --cameras usb|realsense`: an OpenCV device index
    # ("0", quoted), a device path (/dev/video2), a video file, or "realsense" (a D400); None: not wired
    device: str | None = None

    def __post_init__(self):
        _check_image_size(self)
        check_numbers(self, ("fx", "fy"), 0, 1e6, lo_open=True)
        check_number(self, "cx", 0, self.width)
        check_number(self, "cy", 0, self.height)
        if len(self.distortion) not in (4, 5, 8):
            raise ValueError(f"distortion: expected 4, 5 or 8 coefficients, got {len(self.distortion)}")
        check_number(self, "distortion", -1e3, 1e3)
        check_number(self, "rate_hz", 0, MAX_RATE_HZ, lo_open=True)
        check_number(self, "color_min_range_m", 0, 10.0)
        check_number(self, "depth_min_range_m", 0, 100.0)
        check_number(self, "depth_max_range_m", 0, 100.0, lo_open=True)
        if not self.depth_min_range_m < self.depth_max_range_m:
            raise ValueError(f"depth_min_range_m: must be below depth_max_range_m ({self.depth_max_range_m:g}), "
                             f"got {self.depth_min_range_m:g}")
        check_number(self, "depth_noise_m", 0, 1.0)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        return np.asarray(self.distortion, dtype=np.float64)

    @property
    def hfov_deg(self) -> float:
        return math.degrees(2 * math.atan2(self.width / 2, self.fx))

    def project(self, cam_points: np.ndarray) -> np.ndarray:
        """Undistorted pinhole projection of N×3 camera-frame points to N×2 pixels."""
        p = np.asarray(cam_points, dtype=np.float64)
        z = p[:, 2]
        return np.column_stack([self.fx * p[:, 0] / z + self.cx, self.fy * p[:, 1] / z + self.cy])


@dataclass(frozen=True)
class GelSightConfig:
    """The GelSight: its camera's optical frame ``gel`` with the gel surface at z = gel_distance_mm."""

    width: int = 640
    height: int = 480
    pixmm: float = 0.0295             # mm per pixel of the orthographic height map
    gel_distance_mm: float = 25.0
    hand_T_gel: PoseConfig = field(default_factory=PoseConfig)
    calibration: str = "default"      # "default" (shipped, fitted on the real presses) or a path
    rate_hz: float = 30.0
    # The reconstruction's systematic pose error, added to every touch's information (frontends.tactile.info):
    # calibration bias and Poisson drift do not average out over pixels. Measured through the whole
    # chain (image simulator -> reconstruction -> alignment) by `vtloc bench tactile --source gelsight`.
    systematic_rot_deg: float = 2.0
    systematic_trans_mm: float = 0.3     # across the gel
    systematic_depth_mm: float = 0.6     # along the gel's axis: the integrated depth's level drifts most
    device: str | None = None         # the GelSight Mini's UVC source for `vtloc run` (like CameraConfig.device)

    def __post_init__(self):
        _check_image_size(self)
        check_number(self, "pixmm", 0, 1.0, lo_open=True)
        check_number(self, "gel_distance_mm", 0, 1000.0, lo_open=True)
        if not self.calibration.strip():
            raise ValueError("calibration: must be 'default' or the path of a calibration file, got ''")
        check_number(self, "rate_hz", 0, MAX_RATE_HZ, lo_open=True)
        check_number(self, "systematic_rot_deg", 0, 180.0)
        check_numbers(self, ("systematic_trans_mm", "systematic_depth_mm"), 0, 100.0)

    @property
    def field_mm(self) -> tuple[float, float]:
        return self.width * self.pixmm, self.height * self.pixmm

    @property
    def gel_distance_m(self) -> float:
        """The gel surface's distance from the GelSight camera, in m."""
        return 1e-3 * self.gel_distance_mm


@dataclass(frozen=True)
class SafetyConfig:
    """Limits enforced before any robot command is sent."""

    workspace_min_m: tuple[float, float, float] = (-0.8, -0.8, 0.0)
    workspace_max_m: tuple[float, float, float] = (0.8, 0.8, 1.4)
    table_z_m: float = 0.0
    min_table_clearance_m: float = 0.0
    max_speed_mps: float = 0.25
    max_accel_mps2: float = 1.0
    contact_force_n: float = 15.0

    def __post_init__(self):
        check_numbers(self, ("workspace_min_m", "workspace_max_m"), -10.0, 10.0)
        for axis, lo, hi in zip("xyz", self.workspace_min_m, self.workspace_max_m):
            if not lo < hi:
                raise ValueError(f"workspace_max_m: the box needs a positive volume, but its {axis} max {hi:g} m "
                                 f"is not above the {axis} min {lo:g} m of workspace_min_m")
        z_lo, z_hi = self.workspace_min_m[2], self.workspace_max_m[2]
        check_number(self, "table_z_m", z_lo, z_hi)     # the table lies inside the box's z range
        check_number(self, "min_table_clearance_m", 0, 1.0)
        if not self.table_z_m + self.min_table_clearance_m < z_hi:
            raise ValueError(f"min_table_clearance_m: table_z_m + clearance = "
                             f"{self.table_z_m + self.min_table_clearance_m:g} m leaves no room below the "
                             f"workspace top {z_hi:g} m")
        check_number(self, "max_speed_mps", 0, MAX_TCP_SPEED_MPS, lo_open=True)
        check_number(self, "max_accel_mps2", 0, MAX_TCP_ACCEL_MPS2, lo_open=True)
        check_number(self, "contact_force_n", 0, MAX_CONTACT_FORCE_N, lo_open=True)


@dataclass(frozen=True)
class RigConfig:
    name: str
    cameras: list[CameraConfig]
    gelsight: GelSightConfig = field(default_factory=GelSightConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    calibration_uncertainty: CalibrationUncertainty = field(default_factory=CalibrationUncertainty)

    def __post_init__(self):
        if not self.name.strip():
            raise ValueError("name: must not be empty")
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise ValueError(f"cameras: duplicate camera names {names}")
        unknown = sorted(set(self.calibration_uncertainty.cameras) - set(names))
        if unknown:
            raise ValueError(f"calibration_uncertainty.cameras.{unknown[0]}: no such camera in the rig (has {names})")

    def camera(self, name: str) -> CameraConfig:
        for cam in self.cameras:
            if cam.name == name:
                return cam
        raise KeyError(f"no camera {name!r} in rig {self.name!r} (has {[c.name for c in self.cameras]})")

    def hand_T_cam_matrix(self, name: str) -> np.ndarray:
        """``hand_T_cam`` of the named camera as a 4×4 array."""
        return self.camera(name).hand_T_cam.matrix()

    def hand_T_gel_matrix(self) -> np.ndarray:
        """``hand_T_gel`` as a 4×4 array."""
        return self.gelsight.hand_T_gel.matrix()


def load_rig(name_or_path: str | Path = "ur5e_collocated") -> RigConfig:
    """Load a rig by name from ``configs/rig/`` or from a YAML path; the GelSight calibration it names must
    exist (a rig read back from a log's metadata is not held to this: the file stays on the recording
    machine)."""
    path = typed_config.resolve_config("rig", name_or_path)
    rig = typed_config.load_yaml(RigConfig, path)
    calibration = rig.gelsight.calibration
    if calibration != "default" and not Path(calibration).is_file():
        raise ConfigError(f"{path}: gelsight.calibration: no calibration file {calibration!r} (relative paths "
                          f"are from the working folder; 'default' is the shipped calibration)")
    return rig
