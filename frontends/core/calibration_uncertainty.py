"""How well the rig file knows its own numbers: the ``calibration_uncertainty`` block of a rig.

A real cell's rig file is only as good as its calibration. Each camera's frames arrive late (colour
30–70 ms on a RealSense, stamped on arrival by the host), its hand-eye extrinsic is off by the hand-eye
calibration's error (1–2 mm, 0.3–0.6°), and its intrinsics by a few tenths of a percent; the GelSight
mount has its own error, and the UR's absolute kinematics are off by up to a millimetre over the
workspace. This block says by how much, per source, so that the estimator can carry the calibration as
variables with these priors (and calibrate it while it estimates), and the touch gate can weigh it.

Users fill it in from their own calibration (``vtloc calibrate-*`` write it); the defaults are the
typical magnitudes of an uncalibrated cell. ``latency_ms`` is how late a stream's stamps are: a frame
stamped t was exposed at t − latency.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields


def _check(obj, signed: tuple[str, ...] = ()) -> None:
    """Every number finite; every one except ``signed`` also non-negative (a σ or a magnitude)."""
    for f in fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            continue
        if not math.isfinite(value):
            raise ValueError(f"{f.name}: must be finite, got {value}")
        if f.name not in signed and value < 0:
            raise ValueError(f"{f.name}: must be non-negative, got {value}")


@dataclass(frozen=True)
class CameraUncertainty:
    """One camera: its stream latency (and σ), hand-eye σ, intrinsics σ and depth-scale σ."""

    latency_ms: float = 0.0                  # the best guess of how late the frame stamps are
    latency_sigma_ms: float = 70.0           # uncalibrated: 30–70 ms typical, up to 200 ms
    hand_T_cam_sigma_mm: float = 2.0         # per axis: a typical hand-eye calibration's error
    hand_T_cam_sigma_deg: float = 0.6
    focal_sigma_rel: float = 0.003           # relative: 0.3 % of fx and fy
    principal_point_sigma_px: float = 2.0
    depth_scale_sigma_rel: float = 0.01      # stereo depth's scale bias, relative (RGB-D cameras)

    def __post_init__(self):
        _check(self, signed=("latency_ms",))


@dataclass(frozen=True)
class GelSightUncertainty:
    """The GelSight: its stream latency and the mount ``hand_T_gel``."""

    latency_ms: float = 0.0
    latency_sigma_ms: float = 30.0
    hand_T_gel_sigma_mm: float = 0.5
    hand_T_gel_sigma_deg: float = 0.3

    def __post_init__(self):
        _check(self, signed=("latency_ms",))


@dataclass(frozen=True)
class CalibrationUncertainty:
    """Per camera (by rig camera name; a camera not named gets the defaults), the GelSight, and the robot's
    absolute kinematic error (smooth over the workspace; repeatability is far better)."""

    cameras: dict[str, CameraUncertainty] = field(default_factory=dict)
    gelsight: GelSightUncertainty = field(default_factory=GelSightUncertainty)
    kinematics_sigma_mm: float = 1.0

    def __post_init__(self):
        _check(self)

    def camera(self, name: str) -> CameraUncertainty:
        return self.cameras.get(name) or CameraUncertainty()
