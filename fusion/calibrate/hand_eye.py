"""Hand-eye calibration of the rig's cameras from a session of board views.

``calibrate_hand_eye`` reads the log (``session``), keeps the frames each camera took while the hand
stood still (whatever their latency, within the rig's latency window), solves each frame's board pose by
PnP (``board``), drops frames whose reprojection error is an outlier among their camera's, checks that
enough views remain and that they turn about two axes, starts from the best of OpenCV's closed forms
(``closed_form``) and refines every camera jointly in GTSAM (``refine``). The result carries, per camera,
``hand_T_cam`` with its covariance, the intrinsics (refined or the rig's) with theirs, every closed form,
and a report of each view's residuals.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vtloc.frontends.core.charuco import BoardSpec
from vtloc.frontends.core.errors import ConfigError, InputError
from vtloc.frontends.core.poses import matrix_to_rotvec
from vtloc.frontends.core.rig import RigConfig
from vtloc.fusion.calibrate.board import BoardDetector, BoardView, solve_view
from vtloc.fusion.calibrate.closed_form import ClosedForm, closed_forms, mean_pose
from vtloc.fusion.calibrate.refine import CameraInput, Refined, refine
from vtloc.fusion.calibrate.session import (
    BoardSession,
    StillHold,
    assign_to_holds,
    latency_window_ns,
    read_board_session,
    still_holds,
)

log = logging.getLogger(__name__)

MIN_VIEWS = 6
MIN_SPREAD_DEG = 2.0          # RMS turn about the second axis: less is one pose, or one axis
FRAME_OUTLIER_MADS = 5.0      # a frame whose RMS is this many robust sigmas above its camera's median is dropped
FRAME_OUTLIER_FLOOR_PX = 0.3


@dataclass(frozen=True)
class HandEyeSettings:
    refine_intrinsics: bool = True
    max_latency_ms: float | None = None   # the latency window's top; None: the rig's latency + 3σ
    min_views: int = MIN_VIEWS
    max_frames_per_view: int = 30
    min_frames_per_view: int = 5          # fewer: the board was barely seen (out of range, occluded)


@dataclass
class ViewReport:
    """One view (a hold) of one camera: where the hand stood, its frames, their residuals, or why it was dropped."""

    hold: int
    stamp_ns: int
    frames: int
    corners: int
    rms_px: float | None = None           # PnP, mean over the view's frames
    refined_rms_px: float | None = None   # after the joint refinement
    dropped: str | None = None


@dataclass
class CameraHandEye:
    name: str
    hand_T_cam: np.ndarray
    cov: np.ndarray                       # 6×6 [ω, v] in the camera frame (right perturbation)
    sigma_mm: np.ndarray                  # per axis of the hand frame
    sigma_deg: np.ndarray
    K: np.ndarray                         # [fx, fy, cx, cy]
    K_sigma: np.ndarray
    intrinsics_refined: bool
    sigma_px: float
    closed_forms: list[ClosedForm]
    views: list[ViewReport] = field(default_factory=list)

    @property
    def used_views(self) -> int:
        return sum(v.dropped is None for v in self.views)


@dataclass
class HandEyeResult:
    board: str
    cameras: dict[str, CameraHandEye]
    world_T_board: np.ndarray
    holds: int
    sigma_frame: np.ndarray
    sigma_hold: np.ndarray
    metadata: dict = field(default_factory=dict)


def hand_frame_sigmas(hand_T_cam: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis σ (mm, deg) of a mount's translation and rotation, in the hand frame."""
    R = hand_T_cam[:3, :3]
    rot = R @ cov[:3, :3] @ R.T
    trans = R @ cov[3:, 3:] @ R.T
    return 1e3 * np.sqrt(np.diag(trans)), np.degrees(np.sqrt(np.diag(rot)))


def rotation_spread_deg(poses: list[np.ndarray]) -> np.ndarray:
    """RMS turn (deg) of the poses about their mean orientation, along its three principal axes."""
    mean = mean_pose(poses)[:3, :3]
    r = np.array([matrix_to_rotvec(mean.T @ P[:3, :3]) for P in poses])
    return np.degrees(np.linalg.svd(r, compute_uv=False) / math.sqrt(len(poses)))


def check_cameras(rig: RigConfig, cameras: list[str]) -> None:
    """A ConfigError naming a camera the rig does not have (and those it has)."""
    names = [c.name for c in rig.cameras]
    for name in cameras:
        if name not in names:
            raise ConfigError(f"camera {name}: rig {rig.name!r} has no such camera (has {', '.join(names)})")


def calibrate_hand_eye(log_path, spec: BoardSpec, rig: RigConfig, cameras: list[str],
                       settings: HandEyeSettings = HandEyeSettings(),
                       progress: Callable[[int], None] | None = None) -> HandEyeResult:
    """Calibrate ``cameras`` (rig names) from the board views in ``log_path``; raises InputError naming the
    cause when the session cannot calibrate them."""
    check_cameras(rig, cameras)   # before the log is read
    detector = BoardDetector(spec)
    session = read_board_session(log_path, detector, cameras, progress)
    return calibrate_from_session(session, detector, rig, cameras, settings)


def calibrate_from_session(session: BoardSession, detector: BoardDetector, rig: RigConfig, cameras: list[str],
                           settings: HandEyeSettings = HandEyeSettings()) -> HandEyeResult:
    touching = session.contact_stamps_ns
    # the wrist is loaded while the gel touches (frames arrive late: allow half a second): those are no views
    holds = {h.index: h for h in still_holds(session.robot_stamps_ns, session.robot_poses)
             if not np.any((touching >= h.start_ns) & (touching <= h.end_ns + int(0.5e9)))}
    inputs, reports = [], {}
    for name in cameras:
        cam_input, views = _camera_views(session, detector, rig, name, holds, settings)
        inputs.append(cam_input)
        reports[name] = views
    used = sorted({h for c in inputs for h, _ in c.frames})
    hold_poses = {h: holds[h].world_T_hand for h in used}
    boards = []
    for c in inputs:
        per_hold = _per_hold_boards(c)
        boards += [holds[h].world_T_hand @ c.hand_T_cam @ Z for h, Z in per_hold.items()]
    refined = refine(inputs, hold_poses, mean_pose(boards), detector.corners_m)
    out = {}
    for c in inputs:
        out[c.name] = _camera_result(c, refined, reports[c.name], rig, settings)
    return HandEyeResult(str(detector.spec), out, refined.world_T_board, len(used) - len(refined.dropped),
                         refined.sigma_frame, refined.sigma_hold, session.metadata)


def _camera_views(session: BoardSession, detector: BoardDetector, rig: RigConfig, name: str,
                  holds: dict[int, StillHold], settings: HandEyeSettings) -> tuple[CameraInput, list[ViewReport]]:
    cam = rig.camera(name)
    detections = session.detections.get(name, [])
    if not detections:
        raise InputError(f"camera {name}: the board ({detector.spec}) was never detected in its "
                         f"{session.frames.get(name, 0)} frames; check --board (squares, sizes, dictionary) and "
                         f"that /cam/{name}/color holds frames of the board")
    unc = rig.calibration_uncertainty.camera(name)
    window = latency_window_ns(unc.latency_ms, unc.latency_sigma_ms, settings.max_latency_ms)
    by_hold = assign_to_holds(detections, list(holds.values()), window)
    K, dist = cam.K, cam.dist_coeffs
    views: list[ViewReport] = []
    solved: dict[int, list[BoardView]] = {}
    for h, dets in sorted(by_hold.items()):
        dets = dets[: settings.max_frames_per_view]
        ok = [v for v in (solve_view(d, detector.corners_m, K, dist) for d in dets) if v is not None]
        report = ViewReport(h, holds[h].start_ns, len(dets), int(np.mean([len(v.ids) for v in ok])) if ok else 0)
        views.append(report)
        if not ok:
            report.dropped = "PnP failed on every frame"
            continue
        solved[h] = ok
    _drop_outlier_frames(solved, views)
    for report in views:
        if report.hold in solved and len(solved[report.hold]) < settings.min_frames_per_view:
            report.dropped = (f"only {len(solved[report.hold])} good frames of the board while the hand held "
                              f"(need {settings.min_frames_per_view})")
            del solved[report.hold]
    if len(solved) < settings.min_views:
        reasons = sorted({v.dropped.split(" (")[0] for v in views if v.dropped})
        raise InputError(f"camera {name}: only {len(solved)} usable views of the board (need {settings.min_views}); "
                         f"{len(detections)} of its {session.frames.get(name, 0)} frames saw the board, "
                         f"{len(holds)} holds of the hand were found"
                         + (f", views dropped: {'; '.join(reasons)}" if reasons else "") + "; record more views")
    fk = [holds[h].world_T_hand for h in solved]
    spread = rotation_spread_deg(fk)
    if spread[1] < MIN_SPREAD_DEG:
        what = "nearly one pose" if spread[0] < MIN_SPREAD_DEG else "turns about one axis only"
        raise InputError(f"camera {name}: the views come from {what} (RMS turn {spread[0]:.1f}°, {spread[1]:.1f}°, "
                         f"{spread[2]:.1f}° about the principal axes; need {MIN_SPREAD_DEG:g}° about two): "
                         "a degenerate rotation set; tilt and turn the hand between views")
    Z = {h: mean_pose([v.cam_T_board for v in vs]) for h, vs in solved.items()}
    starts = closed_forms([holds[h].world_T_hand for h in Z], list(Z.values()), detector.corners_m)
    best = next((c for c in starts if c.hand_T_cam is not None), None)
    if best is None:
        raise InputError(f"camera {name}: every closed-form hand-eye method failed ({starts[0].error})")
    K_sigma = None
    if settings.refine_intrinsics:
        f_rel = max(unc.focal_sigma_rel, 1e-3) * 10     # a weak prior: the data decide
        pp = max(unc.principal_point_sigma_px, 1.0) * 10
        K_sigma = np.array([f_rel * cam.fx, f_rel * cam.fy, pp, pp])
    frames = [(h, v) for h, vs in sorted(solved.items()) for v in vs]
    K0 = np.array([cam.fx, cam.fy, cam.cx, cam.cy])
    return CameraInput(name, K0, dist, K_sigma, best.hand_T_cam, frames, starts), views


def _drop_outlier_frames(solved: dict[int, list[BoardView]], views: list[ViewReport]) -> None:
    rms = np.array([v.rms_px for vs in solved.values() for v in vs])
    if rms.size < 3:
        return
    med = float(np.median(rms))
    cut = max(med + FRAME_OUTLIER_MADS * 1.4826 * float(np.median(np.abs(rms - med))), FRAME_OUTLIER_FLOOR_PX)
    for report in views:
        vs = solved.get(report.hold)
        if vs is None:
            continue
        kept = [v for v in vs if v.rms_px <= cut]
        if not kept:
            report.dropped = f"reprojection outlier (RMS {min(v.rms_px for v in vs):.2f} px > {cut:.2f} px)"
            del solved[report.hold]
        else:
            solved[report.hold] = kept
            report.rms_px = float(np.mean([v.rms_px for v in kept]))
            report.frames = len(kept)


def _per_hold_boards(c: CameraInput) -> dict[int, np.ndarray]:
    per: dict[int, list[np.ndarray]] = {}
    for h, v in c.frames:
        per.setdefault(h, []).append(v.cam_T_board)
    return {h: mean_pose(vs) for h, vs in per.items()}


def _camera_result(c: CameraInput, refined: Refined, views: list[ViewReport], rig: RigConfig,
                   settings: HandEyeSettings) -> CameraHandEye:
    r = refined.cameras[c.name]
    sigma_mm, sigma_deg = hand_frame_sigmas(r.hand_T_cam, r.cov)
    for report in views:
        if report.dropped is None and report.hold in refined.dropped:
            report.dropped = refined.dropped[report.hold]
        elif report.dropped is None:
            report.refined_rms_px = r.hold_rms_px.get(report.hold)
    return CameraHandEye(c.name, r.hand_T_cam, r.cov, sigma_mm, sigma_deg, r.K, np.sqrt(np.diag(r.K_cov)),
                         settings.refine_intrinsics, r.sigma_px, c.closed_forms, views)
