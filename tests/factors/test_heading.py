"""Heading factor: zero at the true motion's POE, analytic Jacobians, and the pixel→tangent covariance."""

import gtsam
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vtloc.factors.heading import bearing_from_pixel, heading_factor
from vtloc.factors.jacobian_check import max_relative_jacobian_error, pose_values, whitened_error
from vtloc.factors.pose3 import to_pose3
from vtloc.frontends.core.errors import MeasurementError
from vtloc.frontends.core.poses import inverse, make_pose
from vtloc.frontends.core.rig import load_rig

RIG = load_rig()
CAM = RIG.camera("rgbd")
M = CAM.hand_T_cam.matrix()


def _descending_pair(rng):
    """Hand looking down (z toward the table), then a step mostly along its z axis, with play."""
    R_down = Rotation.from_rotvec([np.pi, 0, 0]).as_matrix()
    Xa = make_pose(R_down @ Rotation.from_rotvec(rng.normal(scale=0.05, size=3)).as_matrix(),
                   np.array([0.3, 0.1, 0.8]) + rng.normal(scale=0.05, size=3))
    step = np.array([0.004, -0.003, 0.02]) + rng.normal(scale=0.002, size=3)
    Xb = Xa @ make_pose(Rotation.from_rotvec(rng.normal(scale=0.01, size=3)).as_matrix(), step)
    return Xa, Xb


def _true_poe(Xa, Xb, Ma, Mb):
    p = inverse(Xa @ Ma)[:3, :3] @ ((Xb @ Mb)[:3, 3] - (Xa @ Ma)[:3, 3])
    uvw = CAM.K @ p
    return uvw[:2] / uvw[2]


def test_zero_at_truth_and_jacobians():
    rng = np.random.default_rng(5)
    for trial in range(6):
        Xa, Xb = _descending_pair(rng)
        Mb = M if trial % 2 == 0 else M @ make_pose(t=[0.0, 0.0, 0.001])  # frame offset from its keyframe
        poe = _true_poe(Xa, Xb, M, Mb)
        f = heading_factor(0, 1, CAM.K, M, Mb, poe, np.diag([4.0, 9.0]))
        v = pose_values(Xa, Xb)
        assert np.abs(whitened_error(f, v)).max() < 1e-9
        w = pose_values(Xa, Xb, rng=rng, scale=0.01)
        assert max_relative_jacobian_error(f, w) < 1e-6


def test_residual_responds_to_orientation_play():
    """A 0.3° rotation of camera a that FK does not see moves the whitened residual by about its pixel shift."""
    rng = np.random.default_rng(6)
    Xa, Xb = _descending_pair(rng)
    poe = _true_poe(Xa, Xb, M, M)
    f = heading_factor(0, 1, CAM.K, M, M, poe, np.eye(2))  # 1 px sigma
    v = gtsam.Values()
    v.insert(0, to_pose3(Xa).retract(np.array([np.radians(0.3), 0, 0, 0, 0, 0])))
    v.insert(1, to_pose3(Xb))
    shift_px = CAM.fx * np.radians(0.3)
    assert np.linalg.norm(whitened_error(f, v)) == pytest.approx(shift_px, rel=0.1)


def test_tangent_covariance_matches_sampled_pixels():
    rng = np.random.default_rng(7)
    poe, cov = np.array([400.0, 150.0]), np.array([[25.0, 5.0], [5.0, 16.0]])
    _, B, cov_t = bearing_from_pixel(CAM.K, poe, cov)
    px = rng.multivariate_normal(poe, cov, size=4000)
    w = np.linalg.solve(CAM.K, np.column_stack([px, np.ones(len(px))]).T).T
    r = (w / np.linalg.norm(w, axis=1, keepdims=True)) @ B
    np.testing.assert_allclose(np.cov(r.T), cov_t, rtol=0.1)


def test_same_keyframe_and_bad_covariance_refused():
    with pytest.raises(MeasurementError, match="same keyframe"):
        heading_factor(3, 3, CAM.K, M, M, [320.0, 240.0], np.eye(2))
    with pytest.raises(MeasurementError, match="not symmetric"):
        heading_factor(0, 1, CAM.K, M, M, [320.0, 240.0], np.array([[1.0, 0.5], [0.0, 1.0]]))


def test_far_off_image_poe_is_floored():
    """A POE 100k px out with a 1 px sigma would claim ~1e-7 rad; the floor keeps it at min_sigma_rad."""
    far = [1e5, 240.0]
    raw = heading_factor(0, 1, CAM.K, M, M, far, np.eye(2))
    floored = heading_factor(0, 1, CAM.K, M, M, far, np.eye(2), min_sigma_rad=1e-3)
    raw_sigma = np.sqrt(np.linalg.eigvalsh(raw.noiseModel().covariance()))
    floored_sigma = np.sqrt(np.linalg.eigvalsh(floored.noiseModel().covariance()))
    assert raw_sigma.min() < 1e-5
    np.testing.assert_allclose(floored_sigma.min(), 1e-3, rtol=1e-6)
