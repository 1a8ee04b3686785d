"""The fused estimator: hand keyframes and the static object pose in one factor graph.

Variables: X_k = ``world_T_hand`` at keyframes (robot states decimated by travel) and O = ``world_T_obj``.
Factors: a kinematics prior per keyframe (play as rotation sigma) and FK odometry, camera-pose between
factors, heading factors, and gated tactile factors. Online it runs iSAM2 (``update()`` once per keyframe);
``batch()`` solves the same factors with Levenberg-Marquardt for replay.

Usage::

    est = Estimator(load_rig(), load_estimator_config(), mode="fused", mesh=trimesh_mesh)
    for record_or_measurement in stream:            # in time order
        est.add_robot_state(state)                  # returns True when it made a keyframe
        est.add_cam_pose(cam_pose); est.add_heading(heading)
        decision = est.add_tactile(touch)           # GateDecision, also kept in diagnostics
        estimate = est.update()                     # Estimate: world_T_obj, cov, constrained, ...
    final = est.batch()                             # optional: LM over everything

Feed records in time order, and a robot state before the measurements taken at its stamp: a measurement
is placed on the keyframe at its stamp, or on a buffered robot state (see ``keyframes.py``).

Modes: ``vision`` ignores touches; ``fused`` adds gated tactile factors to the graph; ``sequential`` is the
paper's pipeline (the vision estimate, then replaced by the touch alone: FK at contact · hand_T_gel ·
gel_T_obj, ungated). Bad measurements are never raised out of the estimator: they are skipped, with the
reason recorded in ``diagnostics["skipped"]``.
"""

from __future__ import annotations

import logging
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Literal

import gtsam
import numpy as np

from vtloc.factors.camera_pose import camera_pose_factor
from vtloc.factors.heading import heading_factor
from vtloc.factors.kinematics import kinematics_odometry, kinematics_prior, play_noise
from vtloc.factors.noise import diagonal_sigmas, gaussian_from_covariance, robust
from vtloc.factors.pose3 import from_pose3, to_pose3
from vtloc.factors.tactile import tactile_factor, tactile_whitening
from vtloc.frontends.core.errors import EstimatorError, MeasurementError
from vtloc.frontends.core.measurements import CamPose, Heading, Tactile, check_matrix
from vtloc.frontends.core.poses import check_matrix4
from vtloc.frontends.core.records import RobotState
from vtloc.frontends.core.rig import RigConfig
from vtloc.fusion.estimator.calibration import RigCalibration
from vtloc.fusion.estimator.config import EstimatorConfig
from vtloc.fusion.estimator.contact_point import predicted_contact_obj
from vtloc.fusion.estimator.gating import GateDecision
from vtloc.fusion.estimator.keyframes import OBJ_KEY, Keyframe, KeyframeTrack, Placement
from vtloc.fusion.estimator.solver import Solver
from vtloc.fusion.estimator.touch import SequentialTouch, TouchGate

log = logging.getLogger(__name__)

Mode = Literal["fused", "vision", "sequential"]
MODES = ("fused", "vision", "sequential")


def parse_modes(text: str) -> tuple[str, ...]:
    """A comma list of estimator modes that includes ``fused`` (``--modes``); ValueError names a bad one."""
    modes = tuple(m for m in text.split(",") if m)
    if not modes or set(modes) - set(MODES) or "fused" not in modes:
        raise ValueError(f"expected a comma list from {','.join(MODES)} including fused, got {text!r}")
    return modes


@dataclass
class Estimate:
    """The object pose after an update. ``cov`` is the 6×6 marginal in the right tangent [ω, v] of O."""

    world_T_obj: np.ndarray
    cov: np.ndarray
    constrained: bool                      # False: nothing has seen the object; the pose is a guess
    predicted_contact_obj: np.ndarray | None
    mode: str
    solver: str                            # "isam2", "batch", "sequential" or "none"
    stamp_ns: int | None                   # stamp of the latest keyframe
    diagnostics: dict = field(default_factory=dict)


class Estimator:
    def __init__(
        self,
        rig: RigConfig,
        config: EstimatorConfig | None = None,
        mode: Mode = "fused",
        object_prior: tuple[np.ndarray, np.ndarray] | None = None,
        mesh=None,
        warn_skips: bool = True,
    ):
        if mode not in MODES:
            raise EstimatorError(f"mode: {mode!r} is not one of {MODES}")
        self.rig = rig
        self.config = config or EstimatorConfig()
        self.mode = mode
        # the first skip of each kind is a warning; estimators that see the same inputs beside another
        # (the pipeline's other modes) log theirs at debug, so a user reads each skip once
        self._warn_skips = bool(warn_skips)
        self.mesh = mesh
        self._hand_T_gel = rig.hand_T_gel_matrix()
        c = self.config
        self._solver = Solver(c)
        self._prior_noise = play_noise(np.radians(c.play_deg), c.fk_translation_sigma_m, c.play_pivot_hand_m)
        self._odometry_noise = diagonal_sigmas(
            [np.radians(c.odometry_rotation_sigma_deg)] * 3 + [c.odometry_translation_sigma_m] * 3, "odometry sigmas"
        )
        self._track = KeyframeTrack(c.keyframe_travel_m, c.keyframe_rotation_deg, c.stamp_tolerance_ns,
                                    c.robot_state_buffer, c.max_state_gap_ns, c.max_extrapolation_ns)
        self._gate = TouchGate(self._solver, c)
        self._calib = RigCalibration(rig, self._solver) if c.self_calibration else None
        if self._calib is not None:
            self._solver.reweight = self._calib.rescale_vision
            if mode == "fused":
                self._calib.gel()   # the mount's variable from the start, so that a rejected touch leaves nothing
        self._sequential = SequentialTouch(np.asarray(self._prior_noise.covariance()))
        self._obj_initialized = False
        self._object_prior = None
        if object_prior is not None:
            guess, cov = object_prior
            guess = check_matrix4(guess, "object_prior world_T_obj")
            noise = gaussian_from_covariance(cov, "object_prior covariance")
            self._object_prior = (guess, np.asarray(cov, dtype=np.float64))
            self._init_object(guess, noise)
        self._counts: Counter[str] = Counter()
        self._skipped: deque[dict] = deque(maxlen=200)  # the latest skips; counts cover all of them
        self._decisions: list[GateDecision] = []
        self._update_ms: list[float] = []     # iSAM2 update alone, wall clock
        self._update_cpu_ms: list[float] = []  # the same in process CPU time (robust to a busy machine)
        self._estimate_ms: list[float] = []   # marginal covariance and contact prediction after it

    # ----------------------------------------------------------------------------------- inputs

    def add_robot_state(self, state: RobotState) -> bool:
        """Buffer a robot state; make it a keyframe after enough travel. Returns True for a new keyframe."""
        try:
            fk = check_matrix4(state.world_T_hand, "RobotState.world_T_hand")
        except ValueError as exc:
            return self._skip("robot_state", state.stamp_ns, str(exc))
        refused = self._track.buffer_state(state.stamp_ns, fk)
        if refused:
            return self._skip("robot_state", state.stamp_ns, refused)
        if not self._track.wants_keyframe(fk):
            return False
        self._new_keyframe(state.stamp_ns, fk)
        return True

    def add_cam_pose(self, meas: CamPose) -> bool:
        """Add a camera-pose factor. Returns False (reason in diagnostics) when the measurement is skipped."""
        if not meas.converged:
            return self._skip("cam_pose", meas.stamp_ns, f"not converged: {meas.reason or 'no reason given'}")
        try:
            cam_T_obj = check_matrix4(meas.cam_T_obj, "CamPose.cam_T_obj")
            cov = check_matrix("CamPose.cov", meas.cov, (6, 6), psd=True, allow_singular=False)
            noise = robust(gaussian_from_covariance(cov, "CamPose.cov"), self.config.camera_robust,
                           self.config.camera_huber_k)
            hand_T_cam = self.rig.hand_T_cam_matrix(meas.camera_id)
        except (ValueError, KeyError) as exc:
            return self._skip("cam_pose", meas.stamp_ns, str(exc))
        exposure = self._exposure_ns(meas.camera_id, meas.stamp_ns)
        place = self._place(exposure)
        if isinstance(place, str):
            return self._skip("cam_pose", meas.stamp_ns, place)
        hand_kf_T_cam = place.hand_kf_T_hand @ hand_T_cam   # the camera seen from the keyframe's hand
        if self._calib is not None:
            factor = self._calib.camera_factor(meas.camera_id, meas.stamp_ns, place.keyframe, self._track, cam_T_obj,
                                               noise)
            if isinstance(factor, str):
                return self._skip("cam_pose", meas.stamp_ns, factor)
        else:
            factor = camera_pose_factor(place.keyframe.key, OBJ_KEY, hand_kf_T_cam, cam_T_obj, noise)
        if not self._obj_initialized:
            self._init_object(place.keyframe.world_T_hand_fk @ hand_kf_T_cam @ cam_T_obj, None)
        self._solver.add(factor)
        self._counts["cam_pose"] += 1
        return True

    def add_heading(self, meas: Heading) -> bool:
        """Add a bearing factor between the keyframes of the two frames. Returns False when skipped."""
        if not meas.valid:
            return self._skip("heading", meas.stamp0_ns, f"invalid: {meas.reason or 'no reason given'}")
        try:
            cam = self.rig.camera(meas.camera_id)
            poe = check_matrix("Heading.poe_px", meas.poe_px, (2,))
            cov = check_matrix("Heading.cov_px2", meas.cov_px2, (2, 2), psd=True, allow_singular=False)
        except (ValueError, KeyError) as exc:
            return self._skip("heading", meas.stamp0_ns, str(exc))
        place_a = self._place(self._exposure_ns(meas.camera_id, meas.stamp0_ns))
        place_b = self._place(self._exposure_ns(meas.camera_id, meas.stamp1_ns))
        for place in (place_a, place_b):
            if isinstance(place, str):
                return self._skip("heading", meas.stamp0_ns, place)
        if place_a.keyframe.index == place_b.keyframe.index:
            return self._skip("heading", meas.stamp0_ns, f"both frames fall on keyframe {place_a.keyframe.index}")
        hand_T_cam = cam.hand_T_cam.matrix()
        # each frame's camera seen from its keyframe's hand
        hand_kf_T_cam0, hand_kf_T_cam1 = place_a.hand_kf_T_hand @ hand_T_cam, place_b.hand_kf_T_hand @ hand_T_cam
        baseline = np.linalg.norm((place_b.keyframe.world_T_hand_fk @ hand_kf_T_cam1)[:3, 3]
                                  - (place_a.keyframe.world_T_hand_fk @ hand_kf_T_cam0)[:3, 3])
        if baseline < self.config.heading_min_baseline_m:
            return self._skip("heading", meas.stamp0_ns, f"camera baseline {baseline * 1e3:.2f} mm is too short")
        c = self.config
        try:
            if self._calib is not None:   # the extrinsic is a variable: the factor takes each frame's FK offset
                cam_key, _ = self._calib.camera(cam.name)
                frames = (place_a.hand_kf_T_hand, place_b.hand_kf_T_hand)
            else:
                cam_key, frames = None, (hand_kf_T_cam0, hand_kf_T_cam1)
            factor = heading_factor(place_a.keyframe.key, place_b.keyframe.key, cam.K, *frames, poe, cov,
                                    robust_wrap=lambda n: robust(n, c.heading_robust, c.heading_huber_k),
                                    min_sigma_rad=c.heading_min_sigma_rad, extrinsic_key=cam_key)
        except MeasurementError as exc:
            return self._skip("heading", meas.stamp0_ns, str(exc))
        self._solver.add(factor)
        self._counts["heading"] += 1
        return True

    def add_tactile(self, meas: Tactile, prior_cov: np.ndarray | None = None) -> GateDecision:
        """Gate a touch and, in fused mode, keep its best passing candidate as a factor.

        ``prior_cov`` (sequential mode only): the 6×6 covariance (right tangent of O) of the visual estimate
        the touch was aligned from, kept where the touch does not observe; default this estimator's own.
        """
        decision = self._tactile(meas, prior_cov)
        self._decisions.append(decision)
        return decision

    def probe_tactile(self, meas: Tactile) -> GateDecision:
        """What the gate would decide on ``meas`` (fused mode), keeping nothing: a what-if, for benchmarks
        that ask whether a wrong touch would have been rejected."""
        if self.mode != "fused":
            raise EstimatorError(f"probe_tactile: only the fused mode gates touches, not {self.mode!r}")
        return self._tactile(meas, None, dry_run=True)

    def _tactile(self, meas: Tactile, prior_cov: np.ndarray | None, dry_run: bool = False) -> GateDecision:
        stamp = int(meas.stamp_ns)
        if self.mode == "vision":
            self._counts["tactile_ignored"] += 1
            return GateDecision(stamp, False, "vision mode ignores touch")
        if not meas.valid:
            self._skip("tactile", stamp, f"no contact: {meas.reason or 'no reason given'}")
            return GateDecision(stamp, False, f"no contact: {meas.reason or 'no reason given'}")
        try:
            if prior_cov is not None:
                prior_cov = check_matrix("sequential prior covariance", prior_cov, (6, 6), psd=True)
            poses = [c.gel_T_obj for c in meas.candidates] or [meas.gel_T_obj]
            poses = [check_matrix4(p, f"Tactile candidate {i}") for i, p in enumerate(poses)]
            costs = [c.cost for c in meas.candidates] or [meas.residual]
            info = check_matrix("Tactile.information", meas.information, (6, 6), psd=True)
            whitening = tactile_whitening(info, self.config.tactile_rel_eig_tol, self.config.tactile_max_information)
        except ValueError as exc:
            self._skip("tactile", stamp, str(exc))
            return GateDecision(stamp, False, f"invalid: {exc}")
        place = self._place(stamp)
        if isinstance(place, str):
            self._skip("tactile", stamp, place)
            return GateDecision(stamp, False, place)
        hand_kf_T_gel = place.hand_kf_T_hand @ self._hand_T_gel
        if self.mode == "sequential":
            decision = self._sequential.replace(stamp, place.keyframe, hand_kf_T_gel, poses, costs, whitening,
                                                lambda: self.update().cov if prior_cov is None else prior_cov)
            self._counts["tactile_accepted"] += 1
            return decision
        if not self._obj_initialized:
            self._init_object(place.keyframe.world_T_hand_fk @ hand_kf_T_gel @ poses[0], None)
        c = self.config
        noise = robust(gtsam.noiseModel.Unit.Create(whitening.rank), c.tactile_robust, c.tactile_huber_k)

        def make(i: int):
            if self._calib is not None:
                return self._calib.tactile_factor(place.keyframe, place.hand_kf_T_hand, poses[i], whitening, noise)
            return tactile_factor(place.keyframe.key, OBJ_KEY, hand_kf_T_gel, poses[i], whitening, c.tactile_robust,
                                  c.tactile_huber_k)

        decision = self._gate.gate(stamp, whitening.rank, costs, make, dry_run=dry_run)
        if not dry_run:
            self._counts["tactile_accepted" if decision.accepted else "tactile_rejected"] += 1
        return decision

    # ----------------------------------------------------------------------------------- solving

    def update(self, relinearize_all: bool = False) -> Estimate:
        """One iSAM2 update with everything added since the last one; returns the current estimate.

        ``relinearize_all`` relinearizes every factor at the current estimate until the cost stops falling
        (O(N) rebuilds), as done before a touch; use it for a final estimate that must match ``batch()``.
        """
        t0, c0 = time.perf_counter(), time.process_time()
        self._solver.push()
        if relinearize_all:
            self._solver.converge()
        folded = self._solver.marginalize_old_keyframes(self._track)
        if folded:
            self._counts["marginalized_keyframes"] += folded
        t1, c1 = time.perf_counter(), time.process_time()
        self._update_ms.append(1e3 * (t1 - t0))
        self._update_cpu_ms.append(1e3 * (c1 - c0))
        estimate = self._estimate("isam2", self._solver.pose, self._solver.marginal)
        self._estimate_ms.append(1e3 * (time.perf_counter() - t1))
        return estimate

    def batch(self) -> Estimate:
        """Levenberg-Marquardt over all active factors from the first guesses (offline replay)."""
        graph = gtsam.NonlinearFactorGraph()
        for factor in self._solver.factors.values():
            graph.add(factor)
        if graph.size() == 0:
            return self._estimate("batch", lambda key: None, None)
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(self.config.batch_max_iterations)
        params.setRelativeErrorTol(self.config.batch_relative_error_tol)
        params.setAbsoluteErrorTol(0.0)
        result = gtsam.LevenbergMarquardtOptimizer(graph, self._solver.initial, params).optimize()

        def pose(key):
            return result.atPose3(key) if result.exists(key) else None

        def marginal(key):
            return gtsam.Marginals(graph, result).marginalCovariance(key)

        return self._estimate("batch", pose, marginal)

    @property
    def diagnostics(self) -> dict:
        ms = np.asarray(self._update_ms) if self._update_ms else np.array([np.nan])
        est_ms = np.asarray(self._estimate_ms) if self._estimate_ms else np.array([np.nan])
        return {
            "mode": self.mode,
            "keyframes": len(self._track),
            "factors": dict(self._counts),
            "active_factors": len(self._solver.factors),
            "live_keyframes": self._track.live_count,
            "gating": [d.as_dict() for d in self._decisions],
            "skipped": list(self._skipped),
            "timings": {
                "updates": len(self._update_ms),
                "last_update_ms": float(ms[-1]),
                "median_update_ms": float(np.median(ms)),
                "p95_update_ms": float(np.percentile(ms, 95)),
                "median_estimate_ms": float(np.median(est_ms)),
            },
        }

    @property
    def update_times_ms(self) -> list[float]:
        """Wall-clock time of every iSAM2 update (the ``update()`` calls), in ms."""
        return list(self._update_ms)

    @property
    def update_cpu_times_ms(self) -> list[float]:
        """Process CPU time of every iSAM2 update, in ms (gtsam is single-threaded)."""
        return list(self._update_cpu_ms)

    def last_keyframe_fk(self) -> np.ndarray | None:
        """FK ``world_T_hand`` of the latest keyframe (None before any)."""
        return self._track.keyframes[-1].world_T_hand_fk.copy() if self._track.keyframes else None

    def hand_estimate(self, index: int = -1) -> np.ndarray:
        """Current ``world_T_hand`` estimate of a keyframe (the latest by default; FK once marginalized)."""
        if not self._track.keyframes:
            raise EstimatorError("no keyframes yet: add robot states first")
        kf = self._track.keyframes[index]
        pose = self._solver.pose(kf.key)
        return kf.world_T_hand_fk.copy() if pose is None else from_pose3(pose)

    def calibration(self) -> dict | None:
        """The self-calibrated rig (each camera's hand_T_cam and latency, the gel mount) with 1σ, from the
        current iSAM2 estimate; None without self-calibration."""
        if self._calib is None:
            return None
        return self._calib.report(self._solver.values(), self._solver.marginal)

    def hand_T_gel_estimate(self) -> np.ndarray:
        """The GelSight mount: the self-calibrated estimate, else the rig's."""
        return self._hand_T_gel.copy() if self._calib is None else self._calib.gel_estimate()

    def world_T_cam(self, camera_id: str, stamp_ns: int) -> np.ndarray | None:
        """Where a camera was when it exposed the frame stamped ``stamp_ns``: FK at the latency-corrected
        stamp and the current extrinsic estimate (the rig's values without self-calibration)."""
        hand_T_cam, tau_s = self.rig.hand_T_cam_matrix(camera_id), 0.0
        if self._calib is not None:
            hand_T_cam, tau_s = self._calib.current(camera_id)
        fk = self._track.fk_at(int(stamp_ns - round(1e9 * tau_s)))
        return None if fk is None else fk @ hand_T_cam

    # ----------------------------------------------------------------------------------- internals

    def _exposure_ns(self, camera_id: str, stamp_ns: int) -> int:
        """Where a frame's measurement is placed: its stamp less the latency prior's mean."""
        return stamp_ns if self._calib is None else self._calib.exposure_ns(camera_id, stamp_ns)

    def _skip(self, kind: str, stamp_ns: int, reason: str) -> bool:
        # warn once per kind; every skip is in diagnostics["skipped"] with its reason
        level = logging.WARNING if self._warn_skips and not self._counts[f"skipped_{kind}"] else logging.DEBUG
        log.log(level, "skipped %s at %d: %s (later skips of this kind are logged at debug level)",
                kind, stamp_ns, reason)
        self._skipped.append({"kind": kind, "stamp_ns": int(stamp_ns), "reason": reason})
        self._counts[f"skipped_{kind}"] += 1
        return False

    def _new_keyframe(self, stamp_ns: int, fk: np.ndarray) -> Keyframe:
        prev = self._track.keyframes[-1] if self._track.keyframes else None
        kf = self._track.append(stamp_ns, fk)
        self._solver.insert(kf.key, fk)
        self._solver.add(kinematics_prior(kf.key, fk, self._prior_noise))
        if prev is not None and self.config.odometry:
            self._solver.add(kinematics_odometry(prev.key, kf.key, prev.world_T_hand_fk, fk, self._odometry_noise))
        return kf

    def _init_object(self, guess: np.ndarray, noise) -> None:
        """Insert O; without a caller prior, add a weak one so O is never indeterminate (rank-3 touches)."""
        c = self.config
        if noise is None:
            noise = diagonal_sigmas([c.weak_object_prior_rotation_sigma_rad] * 3
                                    + [c.weak_object_prior_translation_sigma_m] * 3, "weak object prior")
        self._solver.insert(OBJ_KEY, guess)
        self._solver.add(gtsam.PriorFactorPose3(OBJ_KEY, to_pose3(guess), noise))
        self._obj_initialized = True

    def _place(self, stamp_ns: int) -> Placement | str:
        """The keyframe a measurement at ``stamp_ns`` attaches to (promoting one if needed), or why not."""
        place = self._track.locate(stamp_ns)
        if isinstance(place, str):
            return place
        if place.promote_fk is not None:
            # a measured frame newer than the last keyframe: promote its robot state so it is exact
            self._counts["promoted_keyframes"] += 1
            place.keyframe = self._new_keyframe(stamp_ns, place.promote_fk)
            place.promote_fk = None
        elif not np.array_equal(place.hand_kf_T_hand, np.eye(4)):
            self._counts["offset_measurements"] += 1
        return place

    def _has_evidence(self) -> bool:
        return self._counts["cam_pose"] > 0 or self._counts["tactile_accepted"] > 0

    def _estimate(self, solver: str, pose_of, marginal) -> Estimate:
        c = self.config
        last = self._track.keyframes[-1] if self._track.keyframes else None
        stamp = last.stamp_ns if last else None
        diagnostics = self.diagnostics
        if self.mode == "sequential" and self._sequential.result is not None:
            world_T_obj, cov, kf = self._sequential.result
            return Estimate(world_T_obj, cov, True, self._contact(world_T_obj, kf.world_T_hand_fk),
                            self.mode, "sequential", stamp, diagnostics)
        huge = c.underconstrained_sigma**2 * np.eye(6)
        obj = pose_of(OBJ_KEY) if self._obj_initialized else None
        if obj is None:
            guess = self._object_prior[0] if self._object_prior else np.eye(4)
            cov = self._object_prior[1] if self._object_prior else huge
            return Estimate(guess.copy(), cov.copy(), False, None, self.mode, "none", stamp, diagnostics)
        world_T_obj = from_pose3(obj)
        constrained = self._has_evidence()
        if constrained:
            cov = np.asarray(marginal(OBJ_KEY), dtype=np.float64)
            if self._calib is not None:
                # the arm's absolute error moves every measurement the same way, so no factor sees it: it
                # bounds the world-frame estimate from below (isotropic, so the same in O's tangent)
                s = 1e-3 * self.rig.calibration_uncertainty.kinematics_sigma_mm
                cov = cov.copy()
                cov[3:, 3:] += s * s * np.eye(3)
        else:
            cov = self._object_prior[1].copy() if self._object_prior else huge
        hand = pose_of(last.key) if last else None
        contact = self._contact(world_T_obj, from_pose3(hand)) if (hand is not None and constrained) else None
        return Estimate(world_T_obj, 0.5 * (cov + cov.T), constrained, contact, self.mode, solver, stamp,
                        diagnostics)

    def _contact(self, world_T_obj: np.ndarray, world_T_hand: np.ndarray) -> np.ndarray | None:
        if self.mesh is None:
            return None
        return predicted_contact_obj(self.mesh, world_T_obj, world_T_hand @ self._hand_T_gel)
