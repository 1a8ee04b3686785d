"""Trajectory correction from the POE-to-goal pixel error.

The hand is on course when the image of its goal and its POE coincide. With s the goal's normalized
image point (x, y) = ((u − cx)/fx, (v − cy)/fy) at depth Z and s_poe the POE's, the error is
e = s − s_poe. A camera displacement v changes s by L_t v, where L_t is the translational block of the
point interaction matrix,

    L_t(x, y, Z) = [[−1/Z, 0, x/Z], [0, −1/Z, y/Z]],

and displacing the path by Δt = L_t⁺ (−e) brings the goal's image onto the POE. L_t⁺ = Z · [..]⁺, so the
correction scales with Z, the remaining distance along the camera axis. The camera-frame correction is
rotated into the world frame and its z is dropped (the table height is known). Near the image centre
this reduces to the small-angle form Δt ≈ Z·e/f.

Where the paper differs: as typeset, its equation writes Z_W (a world-frame height) in one place and a
stray y in another. The interaction matrix is a camera-frame quantity, so the scale here is
Z, the goal's depth along the camera's optical axis (equal to the world height only for a camera looking
straight down), and each row of L_t involves only its own image coordinate (u with x, v with y) and the
axial term; the stray y has no place in it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vtloc.frontends.core.errors import InputError


def normalized(px, K: np.ndarray) -> np.ndarray:
    """Pixel (u, v) → normalized image coordinates (x, y)."""
    u, v = np.asarray(px, dtype=np.float64)
    return np.array([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]])


def interaction_matrix_translation(x: float, y: float, depth_m: float) -> np.ndarray:
    """The 2×3 translational block of the point interaction matrix at normalized (x, y), depth Z."""
    if not depth_m > 0:
        raise InputError(f"interaction matrix: depth must be positive, got {depth_m}")
    return np.array([[-1.0, 0.0, x], [0.0, -1.0, y]]) / depth_m


def camera_correction(goal_px, poe_px, K: np.ndarray, depth_m: float) -> np.ndarray:
    """Camera-frame path displacement (3,) that brings the goal's image onto the POE."""
    goal_px, poe_px = np.asarray(goal_px, dtype=np.float64), np.asarray(poe_px, dtype=np.float64)
    if not (np.all(np.isfinite(goal_px)) and np.all(np.isfinite(poe_px))):
        raise InputError(f"correction: non-finite pixels goal={goal_px.tolist()} poe={poe_px.tolist()}")
    s, s_poe = normalized(goal_px, K), normalized(poe_px, K)
    L = interaction_matrix_translation(s[0], s[1], depth_m)
    return np.linalg.pinv(L) @ (-(s - s_poe))


def small_angle_correction(goal_px, poe_px, focal_px: float, depth_m: float) -> np.ndarray:
    """The first-order form Δt ≈ Z·e/f in the camera's x, y (for checks)."""
    return depth_m * (np.asarray(goal_px, dtype=np.float64) - np.asarray(poe_px, dtype=np.float64)) / focal_px


def world_correction(delta_cam: np.ndarray, world_R_cam: np.ndarray) -> np.ndarray:
    """Rotate a camera-frame correction into the world and drop its z (the table height is known)."""
    d = np.asarray(world_R_cam, dtype=np.float64) @ np.asarray(delta_cam, dtype=np.float64)
    d[2] = 0.0
    return d


@dataclass
class CameraCorrection:
    """One camera's world-frame correction with its 2×2 (x, y) covariance in m²."""

    camera_id: str
    delta_world: np.ndarray
    cov_xy_m2: np.ndarray


def correction_covariance(cov_px2: np.ndarray, K: np.ndarray, depth_m: float, world_R_cam: np.ndarray):
    """The (x, y) world covariance of a correction whose POE has covariance cov_px2 (first order)."""
    J_cam = depth_m * np.diag([1.0 / K[0, 0], 1.0 / K[1, 1]])          # Δt_cam,xy per POE pixel
    J = np.asarray(world_R_cam)[:2, :2] @ J_cam
    return J @ np.asarray(cov_px2, dtype=np.float64) @ J.T


def combine(corrections: Sequence[CameraCorrection]) -> np.ndarray:
    """Inverse-covariance weighted mean of the cameras' world corrections (z stays 0)."""
    if not corrections:
        raise InputError("combine: no camera corrections")
    info = np.zeros((2, 2))
    vec = np.zeros(2)
    for c in corrections:
        W = np.linalg.inv(c.cov_xy_m2 + 1e-12 * np.eye(2))
        info += W
        vec += W @ c.delta_world[:2]
    out = np.zeros(3)
    out[:2] = np.linalg.solve(info, vec)
    return out
