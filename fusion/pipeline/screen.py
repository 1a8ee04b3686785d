"""Screening of edge-based camera poses before any estimator sees them.

A converged edge solve can still be wrong: started from the coarse step, on speckled depth edges, it may
settle on a local minimum far from the object, and the first solve initializes the object pose. So a
solve enters the graph only when it is plausible (converged, in front of
the camera near the expected range, on the table) and either agrees with ``min_consistent`` earlier
solves (before vision is trusted) or lies near the current estimate (after).
"""

from __future__ import annotations

import dataclasses
import logging

import cv2
import numpy as np

from vtloc.frontends.core.measurements import CamPose
from vtloc.frontends.core.poses import adjoint, inverse, pose_distance_m_rad

log = logging.getLogger(__name__)

RANGE_TOLERANCE = 0.5        # a solve's range may differ from the expected one by this fraction
TABLE_BAND_M = (-0.05, 0.30)  # the object's origin lies this far around the table plane (z = 0)


def despeckle_depth(depth_m: np.ndarray | None, ksize: int) -> np.ndarray | None:
    """Median-filtered depth: isolated noisy returns would otherwise make spurious depth edges.

    Missing returns (NaN/0) stay missing; ``ksize`` ≤ 1 returns the depth unchanged.
    """
    if depth_m is None or ksize <= 1:
        return depth_m
    d = np.asarray(depth_m, dtype=np.float32)
    missing = ~np.isfinite(d) | (d <= 0)
    filtered = cv2.medianBlur(np.where(missing, 0.0, d).astype(np.float32), min(int(ksize) | 1, 5))
    return np.where(missing | (filtered <= 0), np.nan, filtered).astype(np.float64)


def implausible(pose: CamPose, world_T_cam: np.ndarray, expected_range_m: float) -> str:
    """Why a solve cannot be the object ('' if it can): not converged, behind the camera, far from the
    expected range, or off the table plane."""
    if not pose.converged:
        return "not converged"
    world_T_obj = world_T_cam @ np.asarray(pose.cam_T_obj, dtype=np.float64)
    depth = float(pose.cam_T_obj[2, 3])
    if not np.isfinite(world_T_obj).all() or depth <= 0:
        return "behind the camera or not finite"
    if np.isfinite(expected_range_m) and abs(depth - expected_range_m) > RANGE_TOLERANCE * expected_range_m:
        return "range far from the expected one"
    if not TABLE_BAND_M[0] <= world_T_obj[2, 3] <= TABLE_BAND_M[1]:
        return "object off the table plane"
    return ""


class EdgeScreen:
    """Admits edge solves that are plausible and consistent; counts why the others were dropped."""

    def __init__(self, min_consistent: int, agree_m: float, agree_deg: float, gate_m: float, gate_deg: float):
        self.min_consistent = max(1, int(min_consistent))
        self.agree_m, self.agree_deg = agree_m, agree_deg
        self.gate_m, self.gate_deg = gate_m, gate_deg
        self.trusted = False
        self.reference: np.ndarray | None = None
        self._candidates: list[tuple[CamPose, np.ndarray]] = []
        self.dropped: dict[str, int] = {}
        self.admitted = 0
        self.flip_check: dict | None = None     # the pipeline's half-turn check at first trust
        self.restarts = 0
        self.refuted: list[np.ndarray] = []     # where vision was trusted before a restart: a look-alike

    def drop(self, why: str) -> list[CamPose]:
        """Count a solve dropped for ``why``; returns the (no) solves to add."""
        self.dropped[why] = self.dropped.get(why, 0) + 1
        return []

    def screen(self, pose: CamPose, world_T_cam: np.ndarray, expected_range_m: float,
               estimate: np.ndarray | None, estimate_cov: np.ndarray | None = None) -> list[CamPose]:
        """The solves to add now (this one, or on first trust all that agree), in stamp order.

        ``estimate_cov`` (6×6, right tangent [ω, v] of ``estimate``) widens the gate to the estimate's own
        3σ where it is unsure (see ``far_from``)."""
        why = implausible(pose, world_T_cam, expected_range_m)
        if why:
            return self.drop(why)
        world_T_obj = world_T_cam @ np.asarray(pose.cam_T_obj, dtype=np.float64)
        if any(np.linalg.norm(world_T_obj[:3, 3] - T[:3, 3]) <= self.agree_m for T in self.refuted):
            return self.drop("at a look-alike refuted before")
        if self.trusted:
            ref = estimate if estimate is not None else self.reference
            if ref is None:            # just re-seeded: nothing to compare with yet
                self.admitted += 1
                return [pose]
            if self.far_from(world_T_obj, ref, estimate_cov if estimate is not None else None):
                return self.drop("far from the estimate")
            self.admitted += 1
            return [pose]
        self._candidates.append((pose, world_T_obj))
        agreeing = [(p, T) for p, T in self._candidates if self._agree(T, world_T_obj)]
        if len(agreeing) < self.min_consistent:
            log.debug("edge solve of %s at %d pending: object at %s m, %d agreeing", pose.camera_id, pose.stamp_ns,
                      np.round(world_T_obj[:3, 3], 4).tolist(), len(agreeing))
            return []
        self.trusted, self.reference = True, world_T_obj
        dropped = len(self._candidates) - len(agreeing)
        if dropped:
            self.dropped["disagreed before trust"] = self.dropped.get("disagreed before trust", 0) + dropped
        self._candidates = []
        self.admitted += len(agreeing)
        log.info("vision trusted after %d agreeing edge solves", len(agreeing))
        return [p for p, _ in agreeing]

    def _agree(self, a_T: np.ndarray, b_T: np.ndarray) -> bool:
        dt, dr = pose_distance_m_rad(a_T, b_T)
        return dt <= self.agree_m and float(np.degrees(dr)) <= self.agree_deg

    def far_from(self, world_T_obj: np.ndarray, ref: np.ndarray, ref_cov: np.ndarray | None) -> bool:
        """Outside the gate: farther than ``gate_m``/``gate_deg`` and than 3σ of the estimate.

        A fixed gate alone would lock vision out once the estimate drifts along a direction it barely knows
        (a small object's depth, strongly correlated with its tilt): every later, sharper solve would be
        dropped. Widening the gate to the estimate's own 3σ lets them back in.
        """
        dt, dr_rad = pose_distance_m_rad(world_T_obj, ref)
        dr = float(np.degrees(dr_rad))
        if dt <= self.gate_m and dr <= self.gate_deg:
            return False
        if ref_cov is None or not np.all(np.isfinite(ref_cov)):
            return True
        cov = np.asarray(ref_cov, dtype=np.float64)
        cov = 0.5 * (cov + cov.T)
        R = ref[:3, :3]
        # translation gap in the estimate's own axes, measured against (3σ)² ⊕ the fixed gate²
        d = R.T @ (world_T_obj[:3, 3] - ref[:3, 3])
        C_t = 9.0 * cov[3:, 3:] + self.gate_m**2 * np.eye(3)
        rot_sigma_deg = float(np.degrees(np.sqrt(max(np.linalg.eigvalsh(cov[:3, :3]).max(), 0.0))))
        return bool(d @ np.linalg.solve(C_t, d) > 1.0 or dr > max(self.gate_deg, 3.0 * rot_sigma_deg))

    def restart(self, refuted: np.ndarray | None = None) -> None:
        """Distrust vision: the next solves must agree again before any enters the graph. ``refuted`` (a
        world_T_obj; default: where vision was trusted) is a look-alike: solves there are dropped from now on."""
        refuted = self.reference if refuted is None else refuted
        if refuted is not None:
            self.refuted.append(np.asarray(refuted, dtype=np.float64).copy())
        self.trusted, self.reference, self._candidates = False, None, []
        self.restarts += 1

    def report(self) -> dict:
        return {"admitted": self.admitted, "trusted": self.trusted, "pending": len(self._candidates),
                "restarts": self.restarts,
                "dropped": dict(self.dropped), "flip_check": self.flip_check}


def turn_cam_pose(pose, obj_T_turned: np.ndarray):
    """A camera pose of the turned object frame: ``cam_T_obj · F``, its covariance moved by Ad(F⁻¹)."""
    Ad = adjoint(inverse(obj_T_turned))
    return dataclasses.replace(pose, cam_T_obj=pose.cam_T_obj @ obj_T_turned, cov=Ad @ pose.cov @ Ad.T)
