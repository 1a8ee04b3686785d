"""Heading factor: the point of expansion as a bearing constraint on two keyframes.

For a POE measured on camera c between keyframes a and b:
- measured bearing d = normalize(K⁻¹ [u, v, 1]);
- predicted bearing = normalize(R_world_cam,aᵀ (t_world_cam,b − t_world_cam,a)), with world_T_cam = X · hand_T_cam;
- residual = Bᵀ · predicted, where B (3×2) spans the tangent plane at d, so it is zero at truth.
The pixel covariance is carried into that tangent plane by the Jacobian of the bearing, so the factor
whitens with the frontend's own 2×2 uncertainty. It constrains the camera orientation that kinematics
cannot see (the play). A custom factor with analytic Jacobians, checked in the tests.
"""

from __future__ import annotations

import gtsam
import numpy as np

from vtloc.factors.custom import guarded_custom_factor
from vtloc.factors.noise import gaussian_from_covariance
from vtloc.frontends.core.errors import MeasurementError
from vtloc.frontends.core.measurements import check_matrix
from vtloc.frontends.core.poses import skew

# Below this predicted camera travel (m) the bearing is undefined; the norm is regularized instead.
_MIN_TRAVEL_M = 1e-9


def tangent_basis(d: np.ndarray) -> np.ndarray:
    """3×2 orthonormal basis of the plane perpendicular to unit vector d."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    b1 = np.cross(d, helper)
    b1 /= np.linalg.norm(b1)
    return np.column_stack([b1, np.cross(d, b1)])


def bearing_from_pixel(K: np.ndarray, poe_px, cov_px2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(unit bearing d, tangent basis B, 2×2 covariance of the residual Bᵀ·bearing) for a pixel and its cov."""
    K = np.asarray(K, dtype=np.float64)
    poe = check_matrix("heading poe_px", poe_px, (2,))
    cov = check_matrix("heading cov_px2", cov_px2, (2, 2), psd=True, allow_singular=False)
    w = np.linalg.solve(K, np.array([poe[0], poe[1], 1.0]))
    norm = np.linalg.norm(w)
    d = w / norm
    B = tangent_basis(d)
    dd_dw = (np.eye(3) - np.outer(d, d)) / norm
    J = B.T @ dd_dw @ np.linalg.inv(K)[:, :2]  # 2×2: pixel → tangent residual
    return d, B, J @ cov @ J.T


def _travel(Ta: np.ndarray, Tb: np.ndarray, hand_T_cam_a: np.ndarray, hand_T_cam_b: np.ndarray):
    """q: camera b's origin in hand frame a; p: the same in camera frame a; its regularized norm."""
    Ra, Rb = Ta[:3, :3], Tb[:3, :3]
    hand_R_cam_a, hand_t_cam_a = hand_T_cam_a[:3, :3], hand_T_cam_a[:3, 3]
    q = Ra.T @ (Tb[:3, 3] + Rb @ hand_T_cam_b[:3, 3] - Ta[:3, 3])
    p = hand_R_cam_a.T @ (q - hand_t_cam_a)
    return q, p, np.sqrt(p @ p + _MIN_TRAVEL_M**2)


def heading_error(
    X_a: gtsam.Pose3,
    X_b: gtsam.Pose3,
    hand_T_cam_a: np.ndarray,
    hand_T_cam_b: np.ndarray,
    B: np.ndarray,
    want_jacobians: bool,
):
    """Residual Bᵀ·normalize(p) with p = camera-a-frame travel to camera b, and Jacobians wrt X_a, X_b."""
    Ta, Tb = X_a.matrix(), X_b.matrix()   # one conversion each: this runs per linearization
    Ra, Rb = Ta[:3, :3], Tb[:3, :3]
    q, p, norm = _travel(Ta, Tb, hand_T_cam_a, hand_T_cam_b)
    n = p / norm
    e = B.T @ n
    if not want_jacobians:
        return e, None
    dr_dq = (B.T - np.outer(e, n)) @ hand_T_cam_a[:3, :3].T / norm  # 2×3: d(Bᵀ·p/|p|)/dq
    H = np.empty((2, 12))
    H[:, 0:3] = dr_dq @ skew(q)              # dq/dω_a = [q]×
    H[:, 3:6] = -dr_dq                       # dq/dv_a = −I
    H[:, 9:12] = dr_dq @ (Ra.T @ Rb)         # dq/dv_b = Raᵀ Rb
    H[:, 6:9] = -H[:, 9:12] @ skew(hand_T_cam_b[:3, 3])   # dq/dω_b = −Raᵀ Rb [hand_t_cam_b]×
    return e, [H[:, :6], H[:, 6:]]


def heading_error_with_extrinsic(X_a: gtsam.Pose3, X_b: gtsam.Pose3, E: gtsam.Pose3, hand_kf_T_hand_a: np.ndarray,
                                 hand_kf_T_hand_b: np.ndarray, B: np.ndarray, want_jacobians: bool):
    """The heading residual with the camera's ``hand_T_cam`` = E a variable: each frame's camera is
    ``hand_kf_T_hand · E`` from its keyframe. Jacobians wrt X_a, X_b and E (right perturbations)."""
    E_m = E.matrix()
    M_a, M_b = hand_kf_T_hand_a @ E_m, hand_kf_T_hand_b @ E_m
    e, H = heading_error(X_a, X_b, M_a, M_b, B, want_jacobians)
    if H is None:
        return e, None
    Ta, Tb = X_a.matrix(), X_b.matrix()
    _, p, norm = _travel(Ta, Tb, M_a, M_b)
    n = p / norm
    G = (B.T - np.outer(e, n)) / norm       # 2×3: d(Bᵀ·p/|p|)/dp
    # E·Exp([φ, ρ]): p moves by [p]× φ (the camera turns) and by (R_Maᵀ Raᵀ Rb R_Mb − I) ρ (both origins move)
    H_E = np.hstack([G @ skew(p), G @ (M_a[:3, :3].T @ Ta[:3, :3].T @ Tb[:3, :3] @ M_b[:3, :3] - np.eye(3))])
    return e, [H[0], H[1], H_E]


def heading_factor(
    key_a: int,
    key_b: int,
    K: np.ndarray,
    hand_T_cam_a: np.ndarray,
    hand_T_cam_b: np.ndarray,
    poe_px,
    cov_px2,
    robust_wrap=None,
    min_sigma_rad: float = 0.0,
    extrinsic_key: int | None = None,
) -> gtsam.CustomFactor:
    """Bearing factor on (X_a, X_b). ``hand_T_cam_*`` may differ when a frame is offset from its keyframe.

    With ``extrinsic_key`` the camera's ``hand_T_cam`` is a variable E and the factor is on (X_a, X_b, E);
    ``hand_T_cam_*`` are then each frame's ``hand_kf_T_hand`` (the FK offset from its keyframe).
    ``min_sigma_rad`` floors the bearing's angular sigma: a POE far outside the image with a pixel-sized
    covariance would otherwise claim a near-exact direction (its angular error shrinks as 1/r²).
    """
    if key_a == key_b:
        raise MeasurementError(f"heading: both frames map to the same keyframe {key_a}")
    _, B, cov_t = bearing_from_pixel(K, poe_px, cov_px2)
    if min_sigma_rad > 0:
        eigval, eigvec = np.linalg.eigh(cov_t)
        cov_t = eigvec @ np.diag(np.maximum(eigval, min_sigma_rad**2)) @ eigvec.T
    noise = gaussian_from_covariance(cov_t, "heading tangent covariance")
    if robust_wrap is not None:
        noise = robust_wrap(noise)
    hand_T_cam_a = np.asarray(hand_T_cam_a, dtype=np.float64)
    hand_T_cam_b = np.asarray(hand_T_cam_b, dtype=np.float64)
    if extrinsic_key is not None:
        def calibrated_fn(poses, want_jacobians):
            return heading_error_with_extrinsic(poses[0], poses[1], poses[2], hand_T_cam_a, hand_T_cam_b, B,
                                                want_jacobians)

        return guarded_custom_factor("heading (calibrated)", noise, [key_a, key_b, extrinsic_key], calibrated_fn)

    def error_fn(poses, want_jacobians):
        return heading_error(poses[0], poses[1], hand_T_cam_a, hand_T_cam_b, B, want_jacobians)

    return guarded_custom_factor("heading", noise, [key_a, key_b], error_fn)
