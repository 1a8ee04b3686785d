"""Pose helpers round-trip exactly and reject bad input with the bad value named."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vtloc.factors.pose3 import from_pose3, to_pose3
from vtloc.frontends.core import poses

RNG = np.random.default_rng(1234)


def _random_pose(angle=None):
    axis = RNG.normal(size=3)
    axis /= np.linalg.norm(axis)
    ang = RNG.uniform(0, np.pi) if angle is None else angle
    return poses.make_pose(Rotation.from_rotvec(axis * ang).as_matrix(), RNG.normal(size=3))


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-7, 0.3, 2.0, np.pi - 1e-7, np.pi - 1e-12, np.pi])
def test_rtde_round_trip(angle):
    for _ in range(20):
        T = _random_pose(angle)
        back = poses.from_rtde(poses.to_rtde(T))
        assert np.abs(back - T).max() < 1e-12


def test_rtde_vector_near_pi_keeps_rotation():
    # Near π the rotation vector may flip sign; the rotation it encodes must not.
    v = np.array([0.1, 0.2, 0.3, 0.0, 0.0, np.pi - 1e-9])
    T = poses.from_rtde(v)
    assert np.abs(poses.from_rtde(poses.to_rtde(T)) - T).max() < 1e-12


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1.0, np.pi - 1e-9, np.pi])
def test_quaternion_round_trip_and_sign(angle):
    for _ in range(20):
        T = _random_pose(angle)
        q = poses.to_quat_wxyz(T)
        assert q[0] >= 0.0
        assert abs(np.linalg.norm(q) - 1.0) < 1e-12
        back = poses.from_quat_wxyz(q, T[:3, 3])
        assert np.abs(back - T).max() < 1e-12
        # -q is the same rotation
        assert np.abs(poses.from_quat_wxyz(-q, T[:3, 3]) - T).max() < 1e-12


def test_pose3_round_trip_and_gtsam_quaternion_order():
    gtsam = pytest.importorskip("gtsam")
    for _ in range(20):
        T = _random_pose()
        P = to_pose3(T)
        assert np.abs(from_pose3(P) - T).max() < 1e-12
        w, x, y, z = poses.to_quat_wxyz(T)
        # gtsam's Rot3.Quaternion takes w first
        R = gtsam.Rot3.Quaternion(w, x, y, z)
        assert np.abs(R.matrix() - T[:3, :3]).max() < 1e-12


def test_adjoint_matches_gtsam():
    pytest.importorskip("gtsam")
    for _ in range(5):
        T = _random_pose()
        assert np.abs(poses.adjoint(T) - to_pose3(T).AdjointMap()).max() < 1e-12


def test_inverse_and_error():
    T = _random_pose()
    assert np.abs(poses.inverse(T) @ T - np.eye(4)).max() < 1e-12
    turned = T @ poses.make_pose(Rotation.from_rotvec([0, 0, 0.1]).as_matrix(), [0, 0, 0])
    dt, ang = poses.pose_distance_m_rad(T, turned)
    assert dt < 1e-12 and abs(ang - 0.1) < 1e-12


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.eye(3), r"shape \(3, 3\)"),
        (np.full((4, 4), np.nan), "non-finite"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), "not a rotation"),
        (np.diag([2.0, 1.0, 1.0, 1.0]), "not a rotation"),
    ],
)
def test_bad_matrices_raise_value_error(bad, match):
    with pytest.raises(ValueError, match=match):
        poses.check_matrix4(bad)
    with pytest.raises(ValueError):
        poses.to_rtde(bad)


def test_bad_vectors_raise_value_error():
    with pytest.raises(ValueError, match="6 values"):
        poses.from_rtde([0, 0, 0])
    with pytest.raises(ValueError, match="non-finite"):
        poses.from_rtde([0, 0, np.nan, 0, 0, 0])
    with pytest.raises(ValueError, match="zero norm"):
        poses.from_quat_wxyz([0, 0, 0, 0])


def test_look_at_is_opencv_optical_frame():
    T = poses.look_at([0, 0, 1], [0, 0, 0], up=(0, 1, 0))
    poses.check_matrix4(T)
    assert np.allclose(T[:3, 2], [0, 0, -1])  # z forward, toward the target


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-4, 0.3, 2.0, np.pi - 1e-6, np.pi])
def test_rotation_angle_matches_scipy_over_the_whole_range(angle):
    rng = np.random.default_rng(3)
    axis = rng.normal(size=3)
    R = poses.rotvec_to_matrix(angle * axis / np.linalg.norm(axis))
    assert poses.rotation_angle(R) == pytest.approx(Rotation.from_matrix(R).magnitude(), abs=1e-12)


# across both series thresholds (1e-4 rad, and 1e-2 rad short of pi) and the whole range
ANGLES = [0.0, 1e-12, 1e-6, 0.99e-4, 1.01e-4, 0.3, 1.0, 2.0, 3.0, np.pi - 1.01e-2, np.pi - 0.99e-2,
          np.pi - 1e-6, np.pi]


@pytest.mark.parametrize("angle", ANGLES)
def test_rotation_vector_conversions_match_scipy(angle):
    rng = np.random.default_rng(7)
    for _ in range(20):
        axis = rng.normal(size=3)
        v = angle * axis / np.linalg.norm(axis)
        R = poses.rotvec_to_matrix(v)
        assert np.abs(R - Rotation.from_rotvec(v).as_matrix()).max() < 1e-14
        back, ref = poses.matrix_to_rotvec(R), Rotation.from_matrix(R).as_rotvec()
        if angle > np.pi - 1e-6:          # near pi, v and -v are the same rotation
            assert np.abs(poses.rotvec_to_matrix(back) - R).max() < 1e-12
        else:
            assert np.abs(back - ref).max() < 1e-12, (angle, back, ref)


def test_check_matrix4_rejects_a_last_row_and_a_reflection_by_value():
    T = np.eye(4)
    T[3, 0] = 1e-6
    with pytest.raises(ValueError, match="last row"):
        poses.check_matrix4(T)
    mirror = np.diag([1.0, -1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="not a rotation"):
        poses.check_matrix4(mirror)
