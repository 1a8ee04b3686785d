"""The typed measurements the frontends produce and the factors consume.

Every measurement is checked at construction: a non-finite value, a wrong shape, or an asymmetric or
negative-definite covariance raises ``MeasurementError`` naming the field. An invalid measurement (no
estimate) is represented with ``valid=False`` and a ``reason``, and its numeric fields may be NaN.
Covariances and information matrices of poses are 6×6 in GTSAM's right-perturbation tangent [ω, v].
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from vtloc.frontends.core.errors import MeasurementError

SYM_TOL = 1e-9


def check_matrix(name: str, M, shape: tuple[int, ...], *, psd: bool = False, allow_singular: bool = True):
    """Validate a finite (optionally symmetric positive semi-definite) matrix and return it as float64."""
    arr = np.asarray(M, dtype=np.float64)
    if arr.shape != shape:
        raise MeasurementError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise MeasurementError(f"{name}: contains non-finite values")
    if psd:
        scale = max(1.0, float(np.abs(arr).max()))
        if np.abs(arr - arr.T).max() > SYM_TOL * scale:
            raise MeasurementError(f"{name}: not symmetric (max asymmetry {np.abs(arr - arr.T).max():.3g})")
        eig = np.linalg.eigvalsh(0.5 * (arr + arr.T))
        if eig.min() < -1e-9 * scale:
            raise MeasurementError(f"{name}: not positive semi-definite (min eigenvalue {eig.min():.3g})")
        if not allow_singular and eig.min() <= 0:
            raise MeasurementError(f"{name}: singular, but a full-rank matrix is required")
    return arr


def _check_pose(name: str, T) -> np.ndarray:
    arr = check_matrix(name, T, (4, 4))
    R = arr[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or not np.allclose(arr[3], [0, 0, 0, 1]):
        raise MeasurementError(f"{name}: not a rigid transform")
    return arr


@dataclass
class Heading:
    """Point of expansion between two frames of one camera."""

    stamp0_ns: int
    stamp1_ns: int
    camera_id: str
    poe_px: np.ndarray                   # (u, v)
    cov_px2: np.ndarray                  # 2x2
    valid: bool
    method: str                          # "paper" or "improved"
    reason: str = ""

    def __post_init__(self):
        self.poe_px = np.asarray(self.poe_px, dtype=np.float64)
        self.cov_px2 = np.asarray(self.cov_px2, dtype=np.float64)
        if self.valid:
            check_matrix("Heading.poe_px", self.poe_px, (2,))
            check_matrix("Heading.cov_px2", self.cov_px2, (2, 2), psd=True, allow_singular=False)
            if self.stamp1_ns <= self.stamp0_ns:
                raise MeasurementError(f"Heading: stamp1_ns {self.stamp1_ns} must follow stamp0_ns {self.stamp0_ns}")

    @classmethod
    def invalid(cls, stamp0_ns: int, stamp1_ns: int, camera_id: str, method: str, reason: str) -> Heading:
        nan2 = np.full(2, np.nan)
        return cls(stamp0_ns, stamp1_ns, camera_id, nan2, np.full((2, 2), np.nan), False, method, reason)


@dataclass
class CamPose:
    """Object pose in a camera's optical frame from edges."""

    stamp_ns: int
    camera_id: str
    cam_T_obj: np.ndarray                # 4x4
    cov: np.ndarray                      # 6x6, right tangent of cam_T_obj, [rot, trans]
    cost: float
    inlier_fraction: float
    converged: bool
    method: str
    reason: str = ""

    def __post_init__(self):
        if self.converged:
            self.cam_T_obj = _check_pose("CamPose.cam_T_obj", self.cam_T_obj)
            self.cov = check_matrix("CamPose.cov", self.cov, (6, 6), psd=True, allow_singular=False)
            if not np.isfinite(self.cost):
                raise MeasurementError("CamPose.cost: non-finite")

    @property
    def valid(self) -> bool:
        return self.converged


QUALITIES = ("textured", "ridge", "flat", "no_contact")
Quality = Literal["textured", "ridge", "flat", "no_contact"]


@dataclass
class TactileCandidate:
    gel_T_obj: np.ndarray
    cost: float

    def __post_init__(self):
        self.gel_T_obj = _check_pose("TactileCandidate.gel_T_obj", self.gel_T_obj)


@dataclass
class Tactile:
    """Object pose in the GelSight frame from a touch.

    ``information`` may be rank-deficient: it is zero along directions the patch does not observe.
    ``candidates`` holds alternative minima (repetitive texture), best first; ``gel_T_obj`` is the first.
    """

    stamp_ns: int
    gel_T_obj: np.ndarray
    information: np.ndarray              # 6x6 PSD, right tangent of gel_T_obj, [rot, trans]
    quality: Quality
    contact_area_mm2: float
    residual: float
    method: str
    candidates: list[TactileCandidate] = field(default_factory=list)
    reason: str = ""

    def __post_init__(self):
        if self.quality not in QUALITIES:
            raise MeasurementError(f"Tactile.quality: {self.quality!r} is not one of {QUALITIES}")
        if self.quality != "no_contact":
            self.gel_T_obj = _check_pose("Tactile.gel_T_obj", self.gel_T_obj)
            self.information = check_matrix("Tactile.information", self.information, (6, 6), psd=True)

    @property
    def valid(self) -> bool:
        return self.quality != "no_contact"

    @property
    def rank(self) -> int:
        if not self.valid:
            return 0
        eig = np.linalg.eigvalsh(self.information)
        return int(np.sum(eig > 1e-9 * max(1.0, eig.max())))
