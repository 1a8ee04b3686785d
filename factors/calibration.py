"""Factors with the rig's calibration as variables: each camera's ``hand_T_cam`` (E) and stream latency
(τ, seconds), and the GelSight mount ``hand_T_gel`` (G).

A frame stamped t was exposed at t − τ, so its camera pose is ``X_k · A(τ) · E`` with
``A(τ) = FK_k⁻¹ · FK(t − τ)``: the keyframe X_k carries the hand, forward kinematics interpolated at the
corrected stamp carries the offset from the keyframe to the exposure (``FkTrack``). The hand's varying
speed over the approach is what separates τ from a translation of E along the motion.

- ``calibrated_camera_factor`` (X_k, E, O, τ): e = Log(Z⁻¹ · (X_k A(τ) E)⁻¹ · O), Z = cam_T_obj measured.
- ``calibrated_tactile_factor`` (X_k, G, O): the rank-aware tactile residual with the mount a variable.
- ``heading_factor`` in ``factors.heading`` takes E as a variable too (``extrinsic_key``).

Jacobians are analytic (right perturbations; τ by the FK's body velocity), checked in the tests.
"""

from __future__ import annotations

import bisect

import gtsam
import numpy as np

from vtloc.factors.camera_pose import between_error
from vtloc.factors.custom import guarded_custom_factor
from vtloc.factors.pose3 import to_pose3
from vtloc.factors.tactile import TactileWhitening
from vtloc.frontends.core.errors import MeasurementError
from vtloc.frontends.core.poses import matrix_to_rotvec, rotvec_to_matrix


class FkTrack:
    """Forward kinematics over a window of robot states: the pose at any time and its body velocity.

    Between states the translation is linear and the rotation geodesic (as the estimator's state buffer
    interpolates); past either end, the end state's velocity carries on. A single state stands still.
    """

    def __init__(self, stamps_ns, poses):
        stamps = np.asarray(stamps_ns, dtype=np.int64)
        poses = np.asarray(poses, dtype=np.float64)
        if stamps.ndim != 1 or len(stamps) < 1 or poses.shape != (len(stamps), 4, 4):
            raise MeasurementError(f"FkTrack: need stamped 4x4 poses, got {stamps.shape} and {poses.shape}")
        if np.any(np.diff(stamps) <= 0):
            raise MeasurementError("FkTrack: stamps must increase")
        self.stamps_ns = stamps
        self.poses = poses
        self._t0 = int(stamps[0])
        self._s = (stamps - self._t0) / 1e9        # seconds from the first state, for interpolation

    def at(self, stamp_ns: float) -> tuple[np.ndarray, np.ndarray]:
        """(``world_T_hand`` 4×4, body twist velocity [ω, v] per second) at a (fractional) stamp."""
        if len(self._s) == 1:
            return self.poses[0].copy(), np.zeros(6)
        s = (stamp_ns - self._t0) / 1e9
        i = int(np.clip(bisect.bisect_right(self._s, s) - 1, 0, len(self._s) - 2))
        Ta, Tb = self.poses[i], self.poses[i + 1]
        dt = self._s[i + 1] - self._s[i]
        w = (s - self._s[i]) / dt                  # outside [0, 1]: the end segment's velocity carries on
        rel = matrix_to_rotvec(Ta[:3, :3].T @ Tb[:3, :3])
        T = np.eye(4)
        T[:3, :3] = Ta[:3, :3] @ rotvec_to_matrix(w * rel)
        T[:3, 3] = (1 - w) * Ta[:3, 3] + w * Tb[:3, 3]
        V = np.concatenate([rel / dt, T[:3, :3].T @ (Tb[:3, 3] - Ta[:3, 3]) / dt])
        return T, V


def calibrated_camera_factor(hand_key: int, cam_key: int, obj_key: int, latency_key: int, stamp_ns: int,
                             world_T_hand_kf: np.ndarray, track: FkTrack, cam_T_obj_meas: np.ndarray,
                             noise: gtsam.noiseModel.Base, variance_scale: np.ndarray | None = None
                             ) -> gtsam.CustomFactor:
    """A camera pose on (X_k, E, O, τ) for a frame stamped ``stamp_ns`` placed on a keyframe whose FK
    pose is ``world_T_hand_kf``; ``track`` covers the stamps ``stamp_ns − τ`` can reach.

    ``variance_scale`` (a 1-element array the caller may change later, shared by many factors) scales the
    measurement's covariance: the error and Jacobians are divided by its square root when evaluated."""
    Z = to_pose3(cam_T_obj_meas)
    kf_T_world = np.linalg.inv(np.asarray(world_T_hand_kf, dtype=np.float64))
    scale = np.ones(1) if variance_scale is None else variance_scale

    def error_fn(values, want_jacobians):
        e, H = _camera_error(values, want_jacobians)
        w = 1.0 / np.sqrt(scale[0])
        return w * e, None if H is None else [w * h for h in H]

    def _camera_error(values, want_jacobians):
        X, E, world_T_obj, tau = values
        fk, V = track.at(stamp_ns - 1e9 * float(tau[0]))
        A = gtsam.Pose3(kf_T_world @ fk)           # hand_kf_T_hand at the exposure
        AE = A.compose(E)
        world_T_cam = X.compose(AE)
        e, H = between_error(world_T_cam, world_T_obj, Z, want_jacobians)
        if H is None:
            return e, None
        H_cam, H_obj = H
        H_X = H_cam @ AE.inverse().AdjointMap()
        # A(τ + dτ) = A(τ) · Exp(−V dτ): a step on τ is a step −Ad(E⁻¹)·V on the camera
        H_tau = -(H_cam @ E.inverse().AdjointMap() @ V)[:, None]
        return e, [H_X, H_cam, H_obj, H_tau]

    return guarded_custom_factor("camera pose (calibrated)", noise, [hand_key, cam_key, obj_key, latency_key],
                                 error_fn, vector_sizes={3: 1})


def calibrated_tactile_factor(hand_key: int, gel_key: int, obj_key: int, hand_kf_T_hand: np.ndarray,
                              gel_T_obj_meas: np.ndarray, whitening: TactileWhitening,
                              noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    """The tactile residual on (X_k, G, O): the gel at ``X_k · hand_kf_T_hand · G``, whitened by W."""
    Z = to_pose3(gel_T_obj_meas)
    A = to_pose3(hand_kf_T_hand)
    W = whitening.W

    def error_fn(values, want_jacobians):
        X, G, world_T_obj = values
        AG = A.compose(G)
        e, H = between_error(X.compose(AG), world_T_obj, Z, want_jacobians)
        if H is None:
            return W @ e, None
        H_gel, H_obj = H
        return W @ e, [W @ H_gel @ AG.inverse().AdjointMap(), W @ H_gel, W @ H_obj]

    return guarded_custom_factor("tactile (calibrated)", noise, [hand_key, gel_key, obj_key], error_fn)
