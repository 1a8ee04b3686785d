"""Camera-pose factors: zero error at truth, Jacobians, and which adjoint moves a camera-frame covariance."""

import gtsam
import numpy as np
from scipy.spatial.transform import Rotation

from vtloc.factors.camera_pose import (
    camera_frame_to_right_covariance,
    camera_pose_factor,
    camera_pose_factor_with_extrinsic,
    camera_pose_noise,
)
from vtloc.factors.jacobian_check import max_relative_jacobian_error, pose_values, whitened_error
from vtloc.factors.pose3 import to_pose3
from vtloc.frontends.core.poses import adjoint, inverse, make_pose
from vtloc.frontends.core.rig import load_rig


def _random_pose(rng, t_scale=0.5):
    return make_pose(Rotation.from_rotvec(rng.normal(size=3)).as_matrix(), rng.normal(scale=t_scale, size=3))


def _spd(rng, n=6, scale=1e-4):
    A = rng.normal(size=(n, n))
    return scale * (A @ A.T + n * np.eye(n))


def test_between_zero_at_truth_and_jacobians():
    rng = np.random.default_rng(2)
    hand_T_cam = load_rig().camera("rgbd").hand_T_cam.matrix()
    for _ in range(5):
        X, obj = _random_pose(rng), _random_pose(rng)
        cam_T_obj = inverse(X @ hand_T_cam) @ obj
        f = camera_pose_factor(0, 1, hand_T_cam, cam_T_obj, camera_pose_noise(_spd(rng)))
        v = pose_values(X, obj)
        assert np.abs(whitened_error(f, v)).max() < 1e-8
        w = pose_values(X, obj, rng=rng, scale=0.05)
        assert max_relative_jacobian_error(f, w) < 1e-6


def test_extrinsic_variable_factor_zero_at_truth_and_jacobians():
    rng = np.random.default_rng(3)
    for _ in range(5):
        X, E, obj = _random_pose(rng), _random_pose(rng, 0.1), _random_pose(rng)
        cam_T_obj = inverse(X @ E) @ obj
        f = camera_pose_factor_with_extrinsic(0, 1, 2, cam_T_obj, camera_pose_noise(_spd(rng)))
        v = gtsam.Values()
        for k, T in enumerate((X, E, obj)):
            v.insert(k, to_pose3(T))
        assert np.abs(whitened_error(f, v)).max() < 1e-8
        w = gtsam.Values()
        for k, T in enumerate((X, E, obj)):
            w.insert(k, to_pose3(T).retract(rng.normal(scale=0.05, size=6)))
        assert max_relative_jacobian_error(f, w) < 1e-6


def test_camera_frame_covariance_moves_with_adjoint_of_cam_T_obj():
    """exp(ξ)·M = M·exp(Ad(M⁻¹)ξ) holds for M = cam_T_obj; M = hand_T_cam gives the wrong covariance."""
    rng = np.random.default_rng(4)
    hand_T_cam = load_rig().camera("rgbd").hand_T_cam.matrix()
    cam_T_obj = make_pose(Rotation.from_rotvec([0.2, -0.1, 1.0]).as_matrix(), [0.02, -0.03, 0.35])
    M = to_pose3(cam_T_obj)
    # sampled left (camera-frame) perturbations and their exact right-tangent counterparts
    sigmas = np.array([0.002, 0.002, 0.002, 0.0003, 0.0003, 0.003])  # depth (z) weakest
    xis = rng.normal(size=(4000, 6)) * sigmas
    right = np.array([gtsam.Pose3.Logmap(M.between(gtsam.Pose3.Expmap(xi).compose(M))) for xi in xis])
    empirical = np.cov(right.T)
    cov_cam = np.diag(sigmas**2)
    good = camera_frame_to_right_covariance(cov_cam, cam_T_obj)
    Ad_wrong = adjoint(inverse(hand_T_cam))
    wrong = Ad_wrong @ cov_cam @ Ad_wrong.T
    L_inv = np.linalg.inv(np.linalg.cholesky(empirical))

    def mismatch(C):  # unit-free: 0 when C equals the empirical covariance
        return np.linalg.norm(L_inv @ C @ L_inv.T - np.eye(6), 2)

    assert mismatch(good) < 0.15  # sampling error of 4000 draws in 6-D
    assert mismatch(wrong) > 3.0
    # the in-plane translation sigma really changes several-fold
    assert np.sqrt(good[3, 3]) / sigmas[3] > 2.0
