"""Self-calibration: the rig's calibration as variables of the estimator's graph.

Each camera's ``hand_T_cam`` (E_c) and stream latency (τ_c, seconds) and the GelSight mount (G) are
variables, with priors from the rig's ``calibration_uncertainty`` block: the nominal values at the rig's
σ. Camera poses, headings and touches then constrain them together with the object: the hand's varying
speed separates each camera's latency from its extrinsic, the headings its rotation from the wrist
play, and the touch (immune to both) their translation, so a correct touch is not gated out because
vision is biased by a calibration error. ``RigCalibration`` owns those variables: it inserts each one
(with its prior) the first time a measurement needs it, builds the calibrated factors, and reports the
estimates with their σ in the units of the rig file.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np

from vtloc.factors.calibration import FkTrack, calibrated_camera_factor, calibrated_tactile_factor
from vtloc.factors.noise import diagonal_sigmas
from vtloc.factors.pose3 import from_pose3, to_pose3
from vtloc.frontends.core.rig import RigConfig
from vtloc.fusion.estimator.keyframes import OBJ_KEY, Keyframe, KeyframeTrack
from vtloc.fusion.estimator.solver import Solver

GEL_KEY = gtsam.symbol("g", 0)
LATENCY_SPAN_SIGMAS = 5.0          # the FK track of a frame covers the latency prior's ± this many σ
MAX_EARLY_S = 0.02                 # a frame is not exposed after its own stamp by more than this


def extrinsic_key(index: int) -> int:
    return gtsam.symbol("e", index)


def latency_key(index: int) -> int:
    return gtsam.symbol("l", index)


class RigCalibration:
    def __init__(self, rig: RigConfig, solver: Solver):
        self.rig = rig
        self.solver = solver
        self._index = {cam.name: i for i, cam in enumerate(rig.cameras)}
        self._inserted: set[int] = set()
        # Vision's a-posteriori variance factor: the camera factors' covariance is scaled by it, so that
        # solves that disagree with each other more than they claim weigh as little as they deserve.
        self.vision_scale = np.ones(1)
        self._camera_factors: list[gtsam.NoiseModelFactor] = []

    # ------------------------------------------------------------------------------------ variables
    def _pose_variable(self, key: int, nominal: np.ndarray, sigma_mm: float, sigma_deg: float, what: str) -> None:
        if key in self._inserted:
            return
        sigmas = [max(math.radians(sigma_deg), 1e-6)] * 3 + [max(1e-3 * sigma_mm, 1e-7)] * 3
        self.solver.insert(key, nominal)
        self.solver.add(gtsam.PriorFactorPose3(key, to_pose3(nominal), diagonal_sigmas(sigmas, what)))
        self._inserted.add(key)

    def camera(self, name: str) -> tuple[int, int]:
        """The (extrinsic, latency) keys of a camera, inserted with their priors on first use."""
        i = self._index[name]
        unc = self.rig.calibration_uncertainty.camera(name)
        self._pose_variable(extrinsic_key(i), self.rig.hand_T_cam_matrix(name), unc.hand_T_cam_sigma_mm,
                            unc.hand_T_cam_sigma_deg, f"{name} hand_T_cam prior")
        lk = latency_key(i)
        if lk not in self._inserted:
            mean, sigma = self.latency_prior_s(name)
            self.solver.insert_vector(lk, np.array([mean]))
            self.solver.add(gtsam.PriorFactorVector(lk, np.array([mean]),
                                                    gtsam.noiseModel.Isotropic.Sigma(1, max(sigma, 1e-6))))
            self._inserted.add(lk)
        return extrinsic_key(i), lk

    def known_camera(self, name: str) -> tuple[int, int] | None:
        """A camera's keys once its variables are in the graph, else None."""
        i = self._index.get(name)
        return None if i is None or extrinsic_key(i) not in self._inserted else (extrinsic_key(i), latency_key(i))

    def gel(self) -> int:
        unc = self.rig.calibration_uncertainty.gelsight
        self._pose_variable(GEL_KEY, self.rig.hand_T_gel_matrix(), unc.hand_T_gel_sigma_mm, unc.hand_T_gel_sigma_deg,
                            "hand_T_gel prior")
        return GEL_KEY

    def current(self, name: str) -> tuple[np.ndarray, float]:
        """A camera's ``hand_T_cam`` and latency (s) as estimated now; the rig's and the prior's mean before
        the camera's variables are in the graph."""
        keys = self.known_camera(name)
        E = tau = None
        if keys is not None:
            E, tau = self.solver.pose(keys[0]), self.solver.vector(keys[1])
        if E is None or tau is None:
            return self.rig.hand_T_cam_matrix(name), self.latency_prior_s(name)[0]
        return from_pose3(E), float(tau[0])

    def gel_estimate(self) -> np.ndarray:
        """The mount as estimated now (the rig's before the variable is in the graph)."""
        pose = self.solver.pose(GEL_KEY) if GEL_KEY in self._inserted else None
        return self.rig.hand_T_gel_matrix() if pose is None else from_pose3(pose)

    def latency_prior_s(self, name: str) -> tuple[float, float]:
        unc = self.rig.calibration_uncertainty.camera(name)
        return 1e-3 * unc.latency_ms, 1e-3 * unc.latency_sigma_ms

    def exposure_ns(self, name: str, stamp_ns: int) -> int:
        """The exposure stamp of a frame by the latency prior's mean (where it is placed in the graph)."""
        return int(stamp_ns - round(1e9 * self.latency_prior_s(name)[0]))

    # --------------------------------------------------------------------------------------- factors
    def camera_factor(self, name: str, stamp_ns: int, keyframe: Keyframe, track: KeyframeTrack,
                      cam_T_obj: np.ndarray, noise) -> gtsam.CustomFactor | str:
        """The calibrated camera-pose factor of a frame, or why there is none (no FK over its latency span)."""
        mean, sigma = self.latency_prior_s(name)
        span = LATENCY_SPAN_SIGMAS * sigma
        lo_ns = int(stamp_ns - 1e9 * (mean + span))                 # the earliest exposure considered
        hi_ns = int(stamp_ns - 1e9 * max(mean - span, -MAX_EARLY_S))
        fk = track.fk_window(lo_ns, hi_ns)
        if fk is None:
            return f"no forward kinematics over the latency span [{lo_ns}, {hi_ns}]"
        cam_key, lat_key = self.camera(name)
        factor = calibrated_camera_factor(keyframe.key, cam_key, OBJ_KEY, lat_key, stamp_ns, keyframe.world_T_hand_fk,
                                          FkTrack(*fk), cam_T_obj, noise, self.vision_scale)
        self._camera_factors.append(factor)
        return factor

    def rescale_vision(self, values: gtsam.Values, max_scale: float = 100.0) -> bool:
        """Set vision's variance factor from the camera factors' residuals at ``values``: their mean
        squared whitened error per dimension (at unit scale), floored at 1 (vision is never trusted more
        than it claims) and capped. Returns True when it changed (the solver must relinearize)."""
        live = [f for f in self._camera_factors if all(values.exists(k) for k in f.keys())]
        if len(live) < 3:
            return False
        unscaled = sum(2.0 * f.error(values) for f in live) * self.vision_scale[0]
        factor = float(np.clip(unscaled / (6.0 * len(live)), 1.0, max_scale))
        if abs(factor - self.vision_scale[0]) <= 0.05 * self.vision_scale[0]:
            return False
        self.vision_scale[0] = factor
        return True

    def tactile_factor(self, keyframe: Keyframe, hand_kf_T_hand: np.ndarray, gel_T_obj: np.ndarray, whitening,
                       noise) -> gtsam.CustomFactor:
        return calibrated_tactile_factor(keyframe.key, self.gel(), OBJ_KEY, hand_kf_T_hand, gel_T_obj, whitening, noise)

    # --------------------------------------------------------------------------------------- results
    def report(self, values: gtsam.Values, marginal_of) -> dict:
        """The estimated calibration with its 1σ, in the rig file's units (mm, deg, ms), by sensor."""
        out: dict = {"cameras": {}}
        for name, i in self._index.items():
            ek, lk = extrinsic_key(i), latency_key(i)
            if ek not in self._inserted or not values.exists(ek):
                continue
            entry = _pose_report(values.atPose3(ek), marginal_of(ek), self.rig.hand_T_cam_matrix(name))
            entry["latency_ms"] = 1e3 * float(values.atVector(lk)[0])
            entry["latency_sigma_ms"] = 1e3 * float(np.sqrt(np.asarray(marginal_of(lk))[0, 0]))
            out["cameras"][name] = entry
        if GEL_KEY in self._inserted and values.exists(GEL_KEY):
            out["gelsight"] = _pose_report(values.atPose3(GEL_KEY), marginal_of(GEL_KEY), self.rig.hand_T_gel_matrix())
        return out


def _pose_report(pose, cov, nominal: np.ndarray) -> dict:
    from scipy.spatial.transform import Rotation

    T = from_pose3(pose)
    cov = np.asarray(cov, dtype=np.float64)
    delta = np.linalg.inv(nominal) @ T
    return {"matrix": T.tolist(),
            "translation_m": T[:3, 3].tolist(),
            "rpy_deg": Rotation.from_matrix(T[:3, :3]).as_euler("xyz", degrees=True).tolist(),
            "correction_mm": (1e3 * delta[:3, 3]).tolist(),
            "correction_deg": float(np.degrees(np.linalg.norm(Rotation.from_matrix(delta[:3, :3]).as_rotvec()))),
            "sigma_mm": (1e3 * np.sqrt(np.diag(cov)[3:])).tolist(),
            "sigma_deg": np.degrees(np.sqrt(np.diag(cov)[:3])).tolist()}
