"""Pinhole projection of model edge samples and its derivatives, for the improved edge solver.

Poses are perturbed on the right, cam_T_obj·Exp(ξ) with ξ = [ω, v] (GTSAM's Pose3 tangent). For an
object point p the camera point is R p + t and

    ∂p_cam/∂ξ = [−R [p]×, R],   ∂u/∂p_cam = [[fx/z, 0, −fx x/z²], [0, fy/z, −fy y/z²]]

(the point interaction matrix, written for a body-frame twist). With a = ∂u/∂p_cam · R, one row per
image axis, the translation block is a and the rotation block is −a [p]× = (p × a)ᵀ.

The solver calls these on a few hundred samples many times per solve, where numpy's per-call overhead
outweighs the arithmetic: ``linearize`` computes pixels, Jacobian and edge angles from one transform.
"""

from __future__ import annotations

import numpy as np

from vtloc.frontends.core.poses import skew


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """4×4 Exp of a [ω, v] twist (GTSAM's Pose3.Expmap convention), by Rodrigues' formula."""
    w, v = np.asarray(xi[:3], float), np.asarray(xi[3:], float)
    th2 = float(w @ w)
    W = skew(w)
    W2 = W @ W
    if th2 < 1e-18:
        a, b, c = 1.0, 0.5, 1.0 / 6.0
    else:
        th = np.sqrt(th2)
        a, b, c = np.sin(th) / th, (1 - np.cos(th)) / th2, (th - np.sin(th)) / (th2 * th)
    T = np.eye(4)
    T[:3, :3] = np.eye(3) + a * W + b * W2
    T[:3, 3] = (np.eye(3) + b * W + c * W2) @ v
    return T


def project(points_obj: np.ndarray, cam_T_obj: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pinhole pixels (N×2) of object-frame points."""
    p = points_obj @ cam_T_obj[:3, :3].T + cam_T_obj[:3, 3]
    uv = p[:, :2] / p[:, 2:]
    uv *= (K[0, 0], K[1, 1])
    uv += (K[0, 2], K[1, 2])
    return uv


def project_with_jacobian(points_obj: np.ndarray, cam_T_obj: np.ndarray, K: np.ndarray):
    """Pixels (N×2), depths (N,) and ∂u/∂ξ (N×2×6) for a right perturbation of ``cam_T_obj``."""
    uv, J, _, z = _linearize(points_obj, None, cam_T_obj, K)
    return uv, z, J


def linearize(points_obj: np.ndarray, directions_obj: np.ndarray, cam_T_obj: np.ndarray, K: np.ndarray):
    """Pixels (N×2), ∂u/∂ξ (N×2×6) and projected edge angles in [0, π) (N,) in one pass."""
    uv, J, angles, _ = _linearize(points_obj, directions_obj, cam_T_obj, K)
    return uv, J, angles


def _linearize(P: np.ndarray, D: np.ndarray | None, T: np.ndarray, K: np.ndarray):
    R, t = T[:3, :3], T[:3, 3]
    fx, fy = K[0, 0], K[1, 1]
    p = P @ R.T + t
    iz = 1.0 / p[:, 2]
    xy = p[:, :2] * iz[:, None]                       # normalized image coordinates
    uv = xy * (fx, fy) + (K[0, 2], K[1, 2])
    n = len(P)
    A = np.zeros((n, 2, 3))                           # ∂u/∂p_cam
    A[:, 0, 0] = fx * iz
    A[:, 1, 1] = fy * iz
    A[:, :, 2] = xy * iz[:, None] * (-fx, -fy)
    a = A @ R                                         # N×2×3: the translation block
    J = np.empty((n, 2, 6))
    J[..., 3:] = a
    Q = P[:, None, :]
    # p × a, written out (np.cross is slow on short calls)
    J[..., 0] = Q[..., 1] * a[..., 2] - Q[..., 2] * a[..., 1]
    J[..., 1] = Q[..., 2] * a[..., 0] - Q[..., 0] * a[..., 2]
    J[..., 2] = Q[..., 0] * a[..., 1] - Q[..., 1] * a[..., 0]
    angles = None if D is None else _line_angle(D @ R.T, xy, fx, fy)
    return uv, J, angles, p[:, 2]


def _line_angle(d_cam: np.ndarray, xy: np.ndarray, fx: float, fy: float) -> np.ndarray:
    # The image direction of a 3-D direction d at a point is ∝ (fx (d_x − x d_z), fy (d_y − y d_z))/z;
    # the positive 1/z drops out of the angle, and a negative one only adds π.
    du = fx * (d_cam[:, 0] - xy[:, 0] * d_cam[:, 2])
    dv = fy * (d_cam[:, 1] - xy[:, 1] * d_cam[:, 2])
    return np.mod(np.arctan2(dv, du), np.pi)


def projected_line_angle(points_obj, directions_obj, cam_T_obj, K) -> np.ndarray:
    """Image orientation in [0, π) of each model edge sample's projected direction."""
    R, t = cam_T_obj[:3, :3], cam_T_obj[:3, 3]
    p = points_obj @ R.T + t
    return _line_angle(directions_obj @ R.T, p[:, :2] / p[:, 2:], K[0, 0], K[1, 1])


def residuals_and_jacobian(tensor, points_obj, directions_obj, cam_T_obj, K,
                           angles: np.ndarray | None = None):
    """Distance-tensor residuals (N,) in px and their Jacobian (N×6) w.r.t. the right perturbation ξ.

    ``angles`` (the samples' image orientations) are computed at ``cam_T_obj`` unless given; the
    solver holds them fixed within a step.
    """
    uv, J_uv, own = linearize(points_obj, directions_obj, cam_T_obj, K)
    r, grad = tensor.lookup(uv, own if angles is None else angles)
    return r, np.matmul(grad[:, None, :], J_uv)[:, 0]
