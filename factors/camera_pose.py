"""Camera-pose factors: ``world_T_obj = X_k · hand_T_cam · cam_T_obj``.

With a fixed extrinsic this is exactly ``BetweenFactorPose3(X_k, O, hand_T_cam · cam_T_obj_meas, Σ)``:
a constant composed on the left does not change a right perturbation, so a covariance already in the right
tangent of ``cam_T_obj`` (what ``CamPose.cov`` holds) is used as is. A covariance stated as a left
(camera-frame) perturbation must first be moved with :func:`camera_frame_to_right_covariance`. Only when
the extrinsic is itself a variable is a custom factor needed (:func:`camera_pose_factor_with_extrinsic`).
"""

from __future__ import annotations

import gtsam
import numpy as np

from vtloc.factors.custom import guarded_custom_factor
from vtloc.factors.noise import gaussian_from_covariance
from vtloc.factors.pose3 import to_pose3
from vtloc.frontends.core.poses import adjoint, inverse


def camera_frame_to_right_covariance(cov_cam_frame: np.ndarray, cam_T_obj: np.ndarray) -> np.ndarray:
    """Σ of a left perturbation ``exp(ξ) · cam_T_obj`` (camera-frame axes) → Σ in the right tangent.

    ``exp(ξ) · M = M · exp(Ad(M⁻¹) ξ)``, so Σ_right = Ad(M⁻¹) Σ Ad(M⁻¹)ᵀ with M = cam_T_obj (the tests
    check this M against sampled perturbations; M = hand_T_cam would be wrong).
    """
    Ad = adjoint(inverse(cam_T_obj))
    cov = Ad @ np.asarray(cov_cam_frame, dtype=np.float64) @ Ad.T
    return 0.5 * (cov + cov.T)


def camera_pose_factor(
    hand_key: int,
    obj_key: int,
    hand_T_cam: np.ndarray,
    cam_T_obj_meas: np.ndarray,
    noise: gtsam.noiseModel.Base,
) -> gtsam.BetweenFactorPose3:
    """Between factor X_k → O with the measured ``hand_T_obj = hand_T_cam · cam_T_obj``."""
    hand_T_obj = np.asarray(hand_T_cam, dtype=np.float64) @ np.asarray(cam_T_obj_meas, dtype=np.float64)
    return gtsam.BetweenFactorPose3(hand_key, obj_key, to_pose3(hand_T_obj), noise)


def camera_pose_noise(cov_right: np.ndarray) -> gtsam.noiseModel.Base:
    return gaussian_from_covariance(cov_right, "CamPose.cov")


def between_error(a: gtsam.Pose3, b: gtsam.Pose3, measured: gtsam.Pose3, want_jacobians: bool):
    """e = Log(Z⁻¹ · a⁻¹ · b) with right-perturbation Jacobians wrt a and b (BetweenFactor's error)."""
    a_T_b = a.between(b)
    e = gtsam.Pose3.Logmap(measured.between(a_T_b))
    if not want_jacobians:
        return e, None
    Jlog = gtsam.Pose3.LogmapDerivative(e)
    H_b = Jlog
    H_a = -Jlog @ a_T_b.inverse().AdjointMap()
    return e, [H_a, H_b]


def camera_pose_factor_with_extrinsic(
    hand_key: int, cam_key: int, obj_key: int, cam_T_obj_meas: np.ndarray, noise: gtsam.noiseModel.Base
) -> gtsam.CustomFactor:
    """Custom factor on (X_k, E = hand_T_cam, O): e = Log(Z⁻¹ · (X_k E)⁻¹ · O), Z = cam_T_obj_meas."""
    Z = to_pose3(cam_T_obj_meas)

    def error_fn(poses, want_jacobians):
        X, E, world_T_obj = poses
        world_T_cam = X.compose(E)
        e, H = between_error(world_T_cam, world_T_obj, Z, want_jacobians)
        if H is None:
            return e, None
        H_cam, H_obj = H
        # world_T_cam = X·E: a right step on E is a right step on world_T_cam; one on X is moved by Ad(E⁻¹).
        H_X = H_cam @ E.inverse().AdjointMap()
        return e, [H_X, H_cam, H_obj]

    return guarded_custom_factor("camera pose (extrinsic variable)", noise, [hand_key, cam_key, obj_key], error_fn)
