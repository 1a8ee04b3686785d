"""Kinematics prior and odometry: zero error at truth, Jacobians, and the play-about-pivot covariance."""

import gtsam
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vtloc.factors.jacobian_check import max_relative_jacobian_error, pose_values, whitened_error
from vtloc.factors.kinematics import kinematics_odometry, kinematics_prior, play_noise
from vtloc.factors.noise import pivot_rotation_covariance
from vtloc.factors.pose3 import to_pose3
from vtloc.frontends.core.poses import make_pose

PIVOT = np.array([0.0, 0.0, -0.12])


def _random_pose(rng):
    return make_pose(Rotation.from_rotvec(rng.normal(size=3)).as_matrix(), rng.normal(scale=0.5, size=3))


def test_zero_error_at_truth_and_jacobians():
    rng = np.random.default_rng(1)
    noise = play_noise(np.radians(0.3), 1e-4, PIVOT)
    for _ in range(5):
        A, B = _random_pose(rng), _random_pose(rng)
        v = pose_values(A, B)
        prior = kinematics_prior(0, A, noise)
        odo = kinematics_odometry(0, 1, A, B, noise)
        assert np.abs(whitened_error(prior, v)).max() < 1e-9
        assert np.abs(whitened_error(odo, v)).max() < 1e-9
        # random linearization points away from truth
        w = pose_values(A, B, rng=rng, scale=0.05)
        assert max_relative_jacobian_error(prior, w) < 1e-6
        assert max_relative_jacobian_error(odo, w) < 1e-6


def test_pivot_covariance_matches_rotation_about_pivot():
    """A small rotation about the pivot, as a right tangent, lies in the covariance's dominant subspace."""
    omega = np.radians([0.3, -0.2, 0.1])
    fk = make_pose(Rotation.from_rotvec([0.1, 3.0, 0.2]).as_matrix(), [0.3, 0.1, 0.9])
    R = Rotation.from_rotvec(omega).as_matrix()
    hand_T_true = make_pose(R, PIVOT - R @ PIVOT)  # rotate about the pivot, in hand coordinates
    xi = gtsam.Pose3.Logmap(to_pose3(fk).between(to_pose3(fk @ hand_T_true)))
    cov = pivot_rotation_covariance(np.radians(0.3), 1e-9, PIVOT)
    predicted_v = np.cross(PIVOT, xi[:3])
    np.testing.assert_allclose(xi[3:], predicted_v, atol=1e-8)
    # Mahalanobis length of the true play is about |ω|/σ: the covariance is not far off in any direction.
    m = xi @ np.linalg.solve(cov + 1e-18 * np.eye(6), xi)
    assert m == pytest.approx(np.sum(omega**2) / np.radians(0.3) ** 2, rel=1e-3)
