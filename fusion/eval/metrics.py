"""Errors of an object-pose estimate against ground truth, symmetry-aware.

Two frames:
- world: ``world_T_obj`` estimated vs true;
- contact: the object relative to the GelSight at the press, ``gel_T_obj`` from the estimated hand and
  object vs the true ones (its translation is the object's origin seen from the gel), and where on the
  object the touch landed (the gel surface's centre in object coordinates, ``touch_point_error_mm``).
  Every mode is scored at the press: a mode without a keyframe there (vision) with the FK hand.

The play floor: no sensor sees the wrist play at contact, so the GelSight's true pose differs from its
FK pose by the play; that displacement and rotation bounds the world-frame error from below.

Symmetry (``ObjectModel.symmetry``, a ``SymmetryGroup`` about the object's centre; a bare name is taken
about the origin): the error is taken to the truth's equivalent pose nearest the estimate, and the raw
error (``trans_mm_raw``, ``rot_deg_raw``) is kept beside it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.core.poses import inverse, rotation_angle
from vtloc.frontends.objects.symmetry import SymmetryGroup


@dataclass
class PoseError:
    trans_mm: float                             # to the truth's equivalent pose nearest the estimate
    rot_deg: float
    per_axis_mm: tuple[float, float, float]     # estimate − that truth, in the reference frame
    trans_mm_raw: float = float("nan")          # to the truth itself, symmetry ignored
    rot_deg_raw: float = float("nan")

    def as_dict(self) -> dict:
        return asdict(self)


def rotation_angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(rotation_angle(R)))


def as_group(symmetry) -> SymmetryGroup:
    """A ``SymmetryGroup`` (an object's, with its centre) as it is, or a symmetry name about the origin."""
    if isinstance(symmetry, SymmetryGroup):
        return symmetry
    try:
        return SymmetryGroup.from_name(symmetry)
    except ValueError as exc:
        raise InputError(f"symmetry: {exc}") from None


def symmetric_rotation_error_deg(R_est: np.ndarray, R_true: np.ndarray, symmetry="none") -> float:
    """Angle of R_trueᵀ R_est, minimised over the object's symmetry group (rotations in the object frame)."""
    group = as_group(symmetry)
    S = group.nearest(R_true, R_est)[:3, :3]
    return rotation_angle_deg((R_true @ S).T @ R_est)


def pose_error_mm_deg(T_est: np.ndarray, T_true: np.ndarray, symmetry="none") -> PoseError:
    """Error of ``T_est`` against ``T_true`` (same reference frame), modulo the object's symmetry (a name,
    about the origin, or the object's ``SymmetryGroup``, about its centre), the raw error beside it.
    Translation is of the object origin."""
    T_est, T_true = np.asarray(T_est, dtype=np.float64), np.asarray(T_true, dtype=np.float64)
    if T_est.shape != (4, 4) or T_true.shape != (4, 4) or not (np.isfinite(T_est).all() and np.isfinite(T_true).all()):
        raise InputError(f"pose_error_mm_deg: need finite 4x4 poses, got {T_est.shape} and {T_true.shape}")
    equivalent = as_group(symmetry).equivalent(T_true, T_est)
    d = 1e3 * (T_est[:3, 3] - equivalent[:3, 3])
    return PoseError(float(np.linalg.norm(d)), rotation_angle_deg(equivalent[:3, :3].T @ T_est[:3, :3]),
                     tuple(float(x) for x in d), float(1e3 * np.linalg.norm(T_est[:3, 3] - T_true[:3, 3])),
                     rotation_angle_deg(T_true[:3, :3].T @ T_est[:3, :3]))


def contact_frame_error(world_T_obj_est: np.ndarray, world_T_hand_est: np.ndarray, world_T_obj_true: np.ndarray,
                        world_T_hand_true: np.ndarray, hand_T_gel: np.ndarray, symmetry="none",
                        true_hand_T_gel: np.ndarray | None = None) -> PoseError:
    """Error of ``gel_T_obj`` at contact: the object seen from the GelSight, estimated vs true. The
    estimate's gel is at ``hand_T_gel`` (its estimate of the mount), the true one at ``true_hand_T_gel``
    (a real cell's mount differs from the rig's; default: the same)."""
    true_hand_T_gel = hand_T_gel if true_hand_T_gel is None else true_hand_T_gel
    est = inverse(world_T_hand_est @ hand_T_gel) @ world_T_obj_est
    true = inverse(world_T_hand_true @ true_hand_T_gel) @ world_T_obj_true
    return pose_error_mm_deg(est, true, symmetry)


def nees(world_T_obj_est: np.ndarray, cov: np.ndarray, world_T_obj_true: np.ndarray, symmetry="none") -> float:
    """Normalized estimation error squared of a pose: ξᵀ Σ⁻¹ ξ with ξ = Log(T_est⁻¹ · T_true) in the right
    tangent [ω, v] that ``cov`` is in. About 6 (the dimension) when the covariance tells the truth. For a
    symmetric object the truth is taken at its equivalent pose nearest the estimate."""
    import gtsam

    from vtloc.factors.pose3 import to_pose3

    group = as_group(symmetry)
    true = group.equivalent(world_T_obj_true, world_T_obj_est)
    xi = gtsam.Pose3.Logmap(to_pose3(world_T_obj_est).between(to_pose3(true)))
    c = 0.5 * (np.asarray(cov, dtype=np.float64) + np.asarray(cov, dtype=np.float64).T)
    if group.continuous_axis is not None:
        # the turn about a continuous axis is unobservable and was chosen to fit: leave it out
        keep = [k for k in range(6) if k != group.continuous_axis]
        xi, c = xi[keep], c[np.ix_(keep, keep)]
    return float(xi @ np.linalg.solve(c, xi))


def touch_point_error_mm(world_T_obj_est: np.ndarray, world_T_hand_est: np.ndarray, world_T_obj_true: np.ndarray,
                         world_T_hand_true: np.ndarray, hand_T_gel: np.ndarray, gel_distance_m: float,
                         symmetry="none", true_hand_T_gel: np.ndarray | None = None) -> float:
    """Where on the object the touch landed: the gel surface's centre (on the GelSight's axis, at
    ``gel_distance_m``) in object coordinates, estimated vs true (mm). Unlike the contact frame's
    translation, which is the object's origin seen from the gel, a turn of the estimate about the
    contact does not lever it up by the origin's distance. Symmetric objects: to the nearest
    equivalent point (``c2``: the half-turned one; ``cinf``: same height along and distance from the axis)."""
    tip_gel = np.array([0.0, 0.0, float(gel_distance_m), 1.0])
    true_hand_T_gel = hand_T_gel if true_hand_T_gel is None else true_hand_T_gel
    est = (inverse(world_T_obj_est) @ world_T_hand_est @ hand_T_gel @ tip_gel)[:3]
    true = (inverse(world_T_obj_true) @ world_T_hand_true @ true_hand_T_gel @ tip_gel)[:3]
    group = as_group(symmetry)
    S = group.nearest(world_T_obj_true[:3, :3], world_T_obj_est[:3, :3])
    true = (inverse(S) @ np.r_[true, 1.0])[:3]      # the truth's point on its equivalent pose nearest the estimate
    return float(1e3 * np.linalg.norm(est - true))


def play_floor(world_T_hand_fk: np.ndarray, world_T_hand_true: np.ndarray, hand_T_gel: np.ndarray) -> PoseError:
    """The GelSight's displacement and rotation caused by the play at contact (true vs FK pose)."""
    return pose_error_mm_deg(world_T_hand_true @ hand_T_gel, world_T_hand_fk @ hand_T_gel)


def summarize(values, prefix: str = "") -> dict:
    """Median, p95 and worst of a list of errors (NaN-free; empty gives None)."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return {f"{prefix}median": None, f"{prefix}p95": None, f"{prefix}worst": None}
    return {f"{prefix}median": float(np.median(v)), f"{prefix}p95": float(np.percentile(v, 95)),
            f"{prefix}worst": float(v.max())}


class TruthTracker:
    """Keeps the ground truth and FK a stream carries, by stamp, to score estimates after the run."""

    def __init__(self):
        self.truth: dict[int, object] = {}
        self.fk: dict[int, np.ndarray] = {}

    def __call__(self, record) -> None:
        from vtloc.frontends.core.records import GroundTruth, RobotState

        if isinstance(record, GroundTruth):
            self.truth[int(record.stamp_ns)] = record
        elif isinstance(record, RobotState):
            self.fk[int(record.stamp_ns)] = np.asarray(record.world_T_hand, dtype=np.float64)

    @property
    def has_truth(self) -> bool:
        return bool(self.truth)

    def at_contact(self):
        """The last truth in contact (the settled press), else the last one."""
        touching = [s for s, gt in self.truth.items() if gt.in_contact]
        return self.truth[max(touching) if touching else max(self.truth)]

    def fk_near(self, stamp_ns: int, max_gap_ns: int = 20_000_000) -> np.ndarray | None:
        """FK at ``stamp_ns``, between the robot states around it (truth comes at camera and GelSight ticks,
        FK at robot ones): translation interpolated, rotation of the nearer state (it barely turns in 8 ms);
        within ``max_gap_ns`` before the first or after the last state, that state."""
        if not self.fk:
            return None
        stamps = np.array(sorted(self.fk))
        j = int(np.searchsorted(stamps, stamp_ns))
        if j < len(stamps) and stamps[j] == stamp_ns:
            return self.fk[int(stamps[j])]
        if j == 0 or j == len(stamps):
            # past either end (the settled press's truth comes 4 ms after the last robot state in the
            # fused session): the nearest state, when it is close enough that the hand cannot have moved much
            end = int(stamps[0] if j == 0 else stamps[-1])
            return self.fk[end].copy() if abs(stamp_ns - end) <= max_gap_ns else None
        if stamps[j] - stamps[j - 1] > max_gap_ns:
            return None
        a, b = self.fk[int(stamps[j - 1])], self.fk[int(stamps[j])]
        w = (stamp_ns - stamps[j - 1]) / (stamps[j] - stamps[j - 1])
        out = (a if w < 0.5 else b).copy()
        out[:3, 3] = (1 - w) * a[:3, 3] + w * b[:3, 3]
        return out

    def at(self, stamp_ns: int | None):
        """(GroundTruth, FK) at the newest stamp ≤ ``stamp_ns`` (the newest overall when None)."""
        if not self.truth:
            return None, None
        stamps = np.array(sorted(self.truth))
        i = len(stamps) - 1 if stamp_ns is None else max(0, int(np.searchsorted(stamps, stamp_ns, side="right")) - 1)
        s = int(stamps[i])
        return self.truth[s], self.fk.get(s)


def score_estimates(final: dict, estimators: dict, truth: TruthTracker, hand_T_gel: np.ndarray,
                    symmetry="none", gel_distance_m: float | None = None,
                    true_hand_T_gel: np.ndarray | None = None) -> dict:
    """World- and contact-frame errors per mode (with ``gel_distance_m``, also where on the object the
    touch landed: ``touch_point_mm``), the world-frame ``nees``, and the play floor, all at the press; {}
    without truth. Each mode's gel is where its estimator puts it (``hand_T_gel_estimate``, else
    ``hand_T_gel``); the true one at ``true_hand_T_gel`` (default ``hand_T_gel``)."""
    if not truth.has_truth:
        return {}
    out: dict = {"modes": {}}
    at_contact = truth.at_contact()                # every mode's contact frame is taken at the press
    fk_contact = truth.fk_near(at_contact.stamp_ns)
    for mode, est in final.items():
        gt, _ = truth.at(est.stamp_ns)
        world = pose_error_mm_deg(est.world_T_obj, gt.world_T_obj, symmetry)
        entry = {"constrained": bool(est.constrained), "world": world.as_dict(), "contact": None,
                 "nees": nees(est.world_T_obj, est.cov, gt.world_T_obj, symmetry) if est.constrained else None}
        hand = hand_at_contact(estimators[mode], fk_contact)
        gel_est = getattr(estimators[mode], "hand_T_gel_estimate", lambda: hand_T_gel)()
        gel_true = hand_T_gel if true_hand_T_gel is None else true_hand_T_gel
        if hand is not None:
            gt = at_contact
            entry["contact"] = contact_frame_error(est.world_T_obj, hand, gt.world_T_obj, gt.world_T_hand,
                                                   gel_est, symmetry, gel_true).as_dict()
            if gel_distance_m is not None:
                entry["touch_point_mm"] = touch_point_error_mm(est.world_T_obj, hand, gt.world_T_obj,
                                                               gt.world_T_hand, gel_est, gel_distance_m, symmetry,
                                                               gel_true)
        out["modes"][mode] = entry
    if fk_contact is not None:
        gel_true = hand_T_gel if true_hand_T_gel is None else true_hand_T_gel
        out["play_floor"] = play_floor(fk_contact, at_contact.world_T_hand, gel_true).as_dict()
    return out


def hand_at_contact(estimator, fk_contact: np.ndarray | None, same_place_m: float = 5e-4) -> np.ndarray | None:
    """What ``estimator`` holds for the hand at the press: its latest keyframe's estimate when that
    keyframe is where FK puts the hand at the press (the touch made it one), else FK itself (a mode
    whose keyframes end earlier, e.g. vision, knows no more of the hand there); None without FK."""
    last_fk = estimator.last_keyframe_fk()
    if last_fk is not None and (fk_contact is None
                                or np.linalg.norm(last_fk[:3, 3] - fk_contact[:3, 3]) <= same_place_m):
        return estimator.hand_estimate(-1)
    return None if fk_contact is None else fk_contact.copy()
