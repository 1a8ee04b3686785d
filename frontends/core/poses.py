"""Pose conventions in one place.

Poses are 4×4 homogeneous float64 arrays named ``a_T_b`` (the pose of frame b in frame a). Every
conversion between representations lives here: ur-rtde's ``[x, y, z, rx, ry, rz]`` axis-angle vectors and
``wxyz`` quaternions. The factor layer's ``gtsam.Pose3`` conversions are in ``vtloc.factors.pose3``, since
frontends never import GTSAM.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

_ORTHO_TOL = 1e-6
_I3 = np.eye(3)
_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_LAST_ROW_TOL = 1e-9
_SMALL_ANGLE = 1e-4           # rad: below it, the Rodrigues and log-map series are exact to 1e-17
_SMALL_ANGLE2 = _SMALL_ANGLE ** 2
_NEAR_PI = 1e-2               # rad from π: the skew part is too small to give the axis there


def check_matrix4(T, name: str = "pose") -> np.ndarray:
    """Return T as a float64 4×4 rigid transform, or raise ValueError naming what is wrong.

    Called for every robot state (125 Hz per estimator), so the checks avoid NumPy's per-call overheads
    (``allclose``, ``det``, a fresh identity)."""
    arr = np.asarray(T, dtype=np.float64)
    if arr.shape != (4, 4):
        raise ValueError(f"{name}: expected a 4x4 matrix, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: contains non-finite values: {arr.tolist()}")
    if np.abs(arr[3] - _LAST_ROW).max() > _LAST_ROW_TOL:
        raise ValueError(f"{name}: last row must be [0, 0, 0, 1], got {arr[3].tolist()}")
    R = arr[:3, :3]
    err = float(np.abs(R.T @ R - _I3).max())
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if err > _ORTHO_TOL or det < 0:
        raise ValueError(f"{name}: rotation block is not a rotation (orthogonality error {err:.3g})")
    return arr


def _check_vector(v, n: int, name: str) -> np.ndarray:
    arr = np.asarray(v, dtype=np.float64)
    if arr.shape != (n,):
        raise ValueError(f"{name}: expected {n} values, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains non-finite values: {arr.tolist()}")
    return arr


def make_pose(R=None, t=None) -> np.ndarray:
    """Build a 4×4 pose from a 3×3 rotation and a translation (either may be omitted)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = np.asarray(R, dtype=np.float64)
    if t is not None:
        T[:3, 3] = _check_vector(t, 3, "translation")
    return T


def inverse(T) -> np.ndarray:
    """Inverse of a rigid transform, exact for the rotation block."""
    T = np.asarray(T, dtype=np.float64)
    out = np.eye(4)
    R = T[:3, :3]
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def rotvec_to_matrix(rotvec) -> np.ndarray:
    """Rotation vector (rad) → 3×3 matrix, by Rodrigues' formula (a series at small angles): SciPy's
    result without its per-call overhead, which the per-state FK interpolation pays thousands of times."""
    v = _check_vector(rotvec, 3, "rotation vector")
    theta2 = float(v @ v)
    if theta2 < _SMALL_ANGLE2:
        a, b = 1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0
    else:
        theta = np.sqrt(theta2)
        a, b = np.sin(theta) / theta, (1.0 - np.cos(theta)) / theta2
    K = skew(v)
    return _I3 + a * K + b * (K @ K)


def matrix_to_rotvec(R) -> np.ndarray:
    """3×3 rotation → rotation vector (rad, angle in [0, π]), from the skew part of R; SciPy's
    quaternion route only near π, where the skew part vanishes."""
    R = np.asarray(R, dtype=np.float64)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])   # 2 sin(θ) · axis
    theta = rotation_angle(R)
    if theta < _SMALL_ANGLE:
        return 0.5 * (1.0 + theta * theta / 6.0) * w           # θ / sin θ to second order
    if np.pi - theta < _NEAR_PI:
        return Rotation.from_matrix(R).as_rotvec()
    return (theta / np.sin(theta) / 2.0) * w


def rotation_angle(R) -> float:
    """The angle (rad, in [0, π]) of a rotation matrix, ``‖matrix_to_rotvec(R)‖``, accurate at small
    angles (atan2 of the skew part's size and the trace, not arccos of the trace)."""
    sin2 = np.hypot(np.hypot(R[2, 1] - R[1, 2], R[0, 2] - R[2, 0]), R[1, 0] - R[0, 1])
    return float(np.arctan2(0.5 * sin2, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))


def from_rtde(pose6) -> np.ndarray:
    """ur-rtde ``[x, y, z, rx, ry, rz]`` (m, axis-angle rad) → 4×4 ``base_T_tcp``."""
    v = _check_vector(pose6, 6, "ur-rtde pose")
    return make_pose(rotvec_to_matrix(v[3:]), v[:3])


def to_rtde(T) -> list[float]:
    """4×4 → ur-rtde ``[x, y, z, rx, ry, rz]``; the rotation vector has angle in [0, π]."""
    T = check_matrix4(T, "pose for ur-rtde")
    return [*T[:3, 3].tolist(), *matrix_to_rotvec(T[:3, :3]).tolist()]


def from_quat_wxyz(q_wxyz, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Quaternion ``(w, x, y, z)`` plus translation → 4×4. The quaternion is normalized."""
    q = _check_vector(q_wxyz, 4, "quaternion wxyz")
    norm = np.linalg.norm(q)
    if norm < 1e-12:
        raise ValueError(f"quaternion wxyz: zero norm {q.tolist()}")
    w, x, y, z = q / norm
    return make_pose(Rotation.from_quat([x, y, z, w]).as_matrix(), t)


def to_quat_wxyz(T) -> np.ndarray:
    """4×4 → quaternion ``(w, x, y, z)`` with w ≥ 0 (one sign, so round trips are canonical)."""
    T = check_matrix4(T, "pose for quaternion")
    x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
    q = np.array([w, x, y, z])
    return -q if q[0] < 0 else q


def pose_distance_m_rad(a_T_b, a_T_c) -> tuple[float, float]:
    """(translation distance in m, rotation angle in rad) between two poses of the same frame."""
    A = np.asarray(a_T_b, dtype=np.float64)
    B = np.asarray(a_T_c, dtype=np.float64)
    dt = float(np.linalg.norm(A[:3, 3] - B[:3, 3]))
    return dt, rotation_angle(A[:3, :3].T @ B[:3, :3])


def skew(v) -> np.ndarray:
    x, y, z = np.asarray(v, dtype=np.float64)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def adjoint(T) -> np.ndarray:
    """6×6 adjoint of T in GTSAM's [ω, v] tangent order: Ad = [[R, 0], [t^ R, R]]."""
    T = np.asarray(T, dtype=np.float64)
    R, t = T[:3, :3], T[:3, 3]
    Ad = np.zeros((6, 6))
    Ad[:3, :3] = R
    Ad[3:, 3:] = R
    Ad[3:, :3] = skew(t) @ R
    return Ad


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """``world_T_cam`` for an OpenCV optical frame (x right, y down, z forward) at eye looking at target."""
    eye = _check_vector(eye, 3, "eye")
    target = _check_vector(target, 3, "target")
    z = target - eye
    z /= np.linalg.norm(z)
    up = np.asarray(up, dtype=np.float64)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking along up: pick any perpendicular
        x = np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_pose(np.column_stack([x, y, z]), eye)


# Approach orientation: the hand's z axis (the approach direction) points down, x along world x.
WORLD_R_HAND_DOWN = np.diag([1.0, -1.0, -1.0])


def vertical_hand_pose(position) -> np.ndarray:
    """The FK ``world_T_hand`` for a TCP position on the vertical approach (the gel facing down)."""
    return make_pose(WORLD_R_HAND_DOWN, position)
