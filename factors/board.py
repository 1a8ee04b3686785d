"""The board-view factor of a hand-eye calibration: the reprojection of a calibration board's corners in
one camera frame.

On (B, H, X, K): the board's pose in the world ``world_T_board`` (B), the hand's true pose at the frame
``world_T_hand`` (H), the camera's mount ``hand_T_cam`` (X) and its pinhole intrinsics K = [fx, fy, cx, cy]
(a 4-vector); the lens distortion is the rig's, fixed. A board corner p (board frame) is seen at
``π(K, dist, (H·X)⁻¹·B·p)``; the error stacks predicted minus measured pixels of every corner (2M).

Jacobians are analytic: right perturbations of the poses (GTSAM's [ω, v] tangent), the chain through
OpenCV's radial-tangential (and rational) distortion, and K's linear part. The tests check them against
numerical derivatives.
"""

from __future__ import annotations

import gtsam
import numpy as np

from vtloc.factors.custom import FactorShapeError, guarded_custom_factor
from vtloc.frontends.core.poses import adjoint, skew

INTRINSICS_DIM = 4


def _coefficients(dist) -> np.ndarray:
    d = np.zeros(8)
    dist = np.asarray(dist, dtype=np.float64).ravel()
    if dist.size not in (0, 4, 5, 8):
        raise FactorShapeError(f"board view: distortion needs 4, 5 or 8 coefficients, got {dist.size}")
    d[: dist.size] = dist
    return d


def distort(xy: np.ndarray, dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's distortion of normalized points (M×2) and its Jacobian (M×2×2) w.r.t. them."""
    k1, k2, p1, p2, k3, k4, k5, k6 = _coefficients(dist)
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    rad = num / den
    drad_dr2 = ((k1 + r2 * (2 * k2 + 3 * k3 * r2)) * den - num * (k4 + r2 * (2 * k5 + 3 * k6 * r2))) / (den * den)
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    J = np.empty((len(x), 2, 2))
    J[:, 0, 0] = rad + 2 * x * x * drad_dr2 + 2 * p1 * y + 6 * p2 * x
    J[:, 0, 1] = 2 * x * y * drad_dr2 + 2 * p1 * x + 2 * p2 * y
    J[:, 1, 0] = 2 * x * y * drad_dr2 + 2 * p1 * x + 2 * p2 * y
    J[:, 1, 1] = rad + 2 * y * y * drad_dr2 + 6 * p1 * y + 2 * p2 * x
    return np.column_stack([xd, yd]), J


def project(cam_points: np.ndarray, K: np.ndarray, dist) -> np.ndarray:
    """Pixels (M×2) of camera-frame points through intrinsics K = [fx, fy, cx, cy] and the distortion."""
    p = np.asarray(cam_points, dtype=np.float64)
    d, _ = distort(p[:, :2] / p[:, 2:3], np.asarray(dist, dtype=np.float64))
    return d * K[:2] + K[2:]


def board_view_error(B: gtsam.Pose3, H: gtsam.Pose3, X: gtsam.Pose3, K: np.ndarray, corners_board: np.ndarray,
                     pixels: np.ndarray, dist, want_jacobians: bool):
    """The stacked pixel error (2M) of one frame and, when asked, its Jacobians w.r.t. B, H, X and K."""
    Bm, Xm = B.matrix(), X.matrix()
    C = H.compose(X).matrix()                          # world_T_cam
    Rc, tc = C[:3, :3], C[:3, 3]
    world = corners_board @ Bm[:3, :3].T + Bm[:3, 3]
    cam = (world - tc) @ Rc                            # C⁻¹·world, row vectors
    z = cam[:, 2]
    if np.any(z <= 1e-6):
        # behind the camera: no projection; a large constant error keeps the factor defined
        n = len(corners_board)
        err = np.full(2 * n, 1e3)
        jac = [np.zeros((2 * n, 6)), np.zeros((2 * n, 6)), np.zeros((2 * n, 6)), np.zeros((2 * n, INTRINSICS_DIM))]
        return err, (jac if want_jacobians else None)
    xy = cam[:, :2] / z[:, None]
    xyd, Jd = distort(xy, dist)
    predicted = xyd * K[:2] + K[2:]
    err = (predicted - pixels).ravel()
    if not want_jacobians:
        return err, None
    n = len(cam)
    # d(pixel)/d(cam point): diag(f) · distortion · normalization
    Jn = np.zeros((n, 2, 3))
    Jn[:, 0, 0] = 1 / z
    Jn[:, 1, 1] = 1 / z
    Jn[:, 0, 2] = -xy[:, 0] / z
    Jn[:, 1, 2] = -xy[:, 1] / z
    Jp = K[:2][None, :, None] * np.einsum("nij,njk->nik", Jd, Jn)            # n×2×3
    # a right perturbation of the camera: d cam = [cam]x ω − v
    Jc = np.concatenate([np.array([skew(q) for q in cam]), np.broadcast_to(-np.eye(3), (n, 3, 3))], axis=2)
    J_cam = np.einsum("nij,njk->nik", Jp, Jc)                               # n×2×6
    J_X = J_cam.reshape(2 * n, 6)
    J_H = J_X @ adjoint(np.linalg.inv(Xm))
    # a right perturbation of the board: d world = R_B ([−p]x ω + v), seen in the camera through Rc^T
    RcB = Rc.T @ Bm[:3, :3]
    Jb = np.concatenate([np.einsum("ij,njk->nik", RcB, -np.array([skew(p) for p in corners_board])),
                         np.broadcast_to(RcB, (n, 3, 3))], axis=2)
    J_B = np.einsum("nij,njk->nik", Jp, Jb).reshape(2 * n, 6)
    J_K = np.zeros((n, 2, INTRINSICS_DIM))
    J_K[:, 0, 0], J_K[:, 1, 1] = xyd[:, 0], xyd[:, 1]
    J_K[:, 0, 2] = J_K[:, 1, 3] = 1.0
    return err, [J_B, J_H, J_X, J_K.reshape(2 * n, INTRINSICS_DIM)]


def board_view_factor(board_key: int, hand_key: int, cam_key: int, intrinsics_key: int, corners_board: np.ndarray,
                      pixels: np.ndarray, dist, noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    """One frame's board corners (board frame, M×3) seen at ``pixels`` (M×2) on (B, H, X, K)."""
    corners_board = np.asarray(corners_board, dtype=np.float64)
    pixels = np.asarray(pixels, dtype=np.float64)
    if corners_board.ndim != 2 or corners_board.shape[1] != 3 or pixels.shape != (len(corners_board), 2):
        raise FactorShapeError(f"board view: need M×3 corners and M×2 pixels, got {corners_board.shape} and "
                               f"{pixels.shape}")
    if int(noise.dim()) != 2 * len(corners_board):
        raise FactorShapeError(f"board view: the noise model has dimension {noise.dim()}, the frame "
                               f"{2 * len(corners_board)}")
    dist = _coefficients(dist)

    def error_fn(values, want_jacobians):
        B, H, X, K = values
        return board_view_error(B, H, X, K, corners_board, pixels, dist, want_jacobians)

    return guarded_custom_factor("board view", noise, [board_key, hand_key, cam_key, intrinsics_key], error_fn,
                                 vector_sizes={3: INTRINSICS_DIM})
