"""The paper's closed-loop approach with POE trajectory correction.

The schedule over 100 waypoints: execute 1–20; track 21–40 and correct the goal at 40, replanning the
remaining 60; execute 41–60; track 61–80 and correct at 80; finish at the goal. In a tracking window each
camera turns its frames into POEs and, with the goal's pixel in the same frames, into a world-frame goal
correction (``frontends.servo_correction``); the cameras are combined by their covariances (the paper's
method: a plain mean).

- ``method="paper"``: Algorithm 1 across each 10 cm of travel in the window (the paper's window; shorter
  spans close in, where 10 cm would be more scale change than flow survives), the corrections averaged
  over the window (``paper_span_m=None``: on every consecutive pair);
- ``method="improved"``: one derotated POE per camera over the whole window: the line fitted through
  the chained camera centres (``frontends.poe_windows.improved_line``), seen from the window's middle
  frame, with that frame's own play offset from the line removed from the correction.

The goal's pixel comes from a ``TargetObserver``. ``OracleTarget`` stands in for a detector: it projects
the point where the camera must be when the hand touches the target through the camera's *true* pose, so
it sees what a perfect detector in that image would. The hook ``goal_hook(waypoint, poe_goal, cov_xy,
window)`` lets a fused estimator supply a better goal later (the better by covariance).

The world is anything with ``advance(to_waypoint) -> records``, ``replan(goal_xyz, from_waypoint)``,
``waypoint``, ``n_waypoints`` and a ``tracking`` switch (the sim world, or ``PlanarServoWorld``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import pairwise
from typing import Literal, Protocol

import numpy as np

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.core.poses import inverse
from vtloc.frontends.core.records import CameraFrame, GroundTruth, RobotState
from vtloc.frontends.core.rig import CameraConfig, RigConfig
from vtloc.frontends.poe.improved import ImprovedPOEConfig
from vtloc.frontends.poe.paper import PaperPOEConfig, estimate_poe_paper
from vtloc.frontends.poe.servo_correction import (
    CameraCorrection,
    camera_correction,
    combine,
    correction_covariance,
    world_correction,
)
from vtloc.frontends.poe.windows import WindowFrame, improved_line

log = logging.getLogger(__name__)

Method = Literal["paper", "improved"]
PAPER_SPAN_M = 0.10      # the paper chose 10 cm windows
# Flow breaks beyond a scale change of about 1.2× between its two frames. Far out a 10 cm span
# stays under it; in the second window (40 → 20 cm) a 10 cm span is a 1.3–1.5× change, so spans there are
# shortened to keep each within this ratio of camera-to-table range. 20 sim trials at 0.25° play: median
# 5.48 → 5.03 mm, max 50.1 → 12.3 mm (the worst trial's second correction no longer jumps 50 mm); over
# 40 trials (seeds 0-39) the median is 5.45 mm, so the paper's 5 mm is not reached.
PAPER_MAX_SCALE = 1.2
# The improved POE registers every frame of a window: its line through the camera centres then has 3×
# the points of one frame per cm (stride 3). 20 sim trials at 0.3° play: median 2.26 → 1.70 mm, max 5.42 →
# 4.73 mm; at the calibrated 0.25°, 1.65 mm and 4.09 mm.
IMPROVED_STRIDE = 1
WORLD_UP = np.array([0.0, 0.0, 1.0])


# After the paper's last window (80 of 100), the fused goal replans once more at 90, 10 cm above the
# contact: the object estimate keeps sharpening as the hand closes in. bench servo --estimator fused, 20
# trials: median 1.105 -> 0.976 mm, max 2.88 -> 2.36 mm (goal median 0.86 -> 0.56 mm).
FINAL_REPLAN_FRACTION = 0.9
LATE_REPLAN_MAX_MOVE_M = 0.005   # such a replan moved the goal by at most 1.6 mm in those 20 trials


def final_replans(waypoints: int) -> tuple[int, ...]:
    """vtloc's replans after the paper's windows, for an approach of ``waypoints``."""
    return (round(FINAL_REPLAN_FRACTION * waypoints),)


def late_replan_move(goal, new_goal) -> tuple[float, bool]:
    """The lateral move (m) of a late replan from ``goal`` to ``new_goal``, and whether it is refused: a
    late replan only refines the goal; a jump that late is the estimate turning, and following it would
    make the touch miss."""
    move = float(np.linalg.norm(np.asarray(new_goal, dtype=np.float64)[:2] - np.asarray(goal, dtype=np.float64)[:2]))
    return move, move > LATE_REPLAN_MAX_MOVE_M


@dataclass(frozen=True)
class ServoSchedule:
    """Tracking windows (first, last) waypoint: frames after ``first`` are tracked, the goal fixed at ``last``."""

    windows: tuple[tuple[int, int], ...] = ((20, 40), (60, 80))
    final_waypoint: int = 100
    # Waypoints after the last window where only the goal hook replans (no tracking): a fused goal needs no
    # window, and the object estimate keeps sharpening as the hand closes in. Empty: the paper's schedule.
    hook_replans: tuple[int, ...] = ()


class TargetObserver(Protocol):
    def __call__(self, cam: CameraConfig, frame: CameraFrame, world_T_hand_fk: np.ndarray,
                 truth: GroundTruth | None) -> tuple[np.ndarray, float] | None:
        """The goal's pixel in ``frame`` and its depth along the camera axis (m), or None if unseen."""


class OracleTarget:
    """A perfect target detector: the camera's touch-time position seen through its true pose.

    The cameras sit beside the GelSight, so the hand is on course when each camera heads for where it
    will be at contact, ``vertical_hand_pose(target) · hand_T_cam``, not for the target itself.
    """

    def __init__(self, target_world_xyz, pixel_noise_px: float = 0.0, seed: int = 0):
        from vtloc.frontends.core.poses import vertical_hand_pose

        self.contact_hand = vertical_hand_pose(np.asarray(target_world_xyz, dtype=np.float64))
        self.pixel_noise_px = float(pixel_noise_px)
        self.rng = np.random.default_rng(seed)

    def __call__(self, cam, frame, world_T_hand_fk, truth):
        if truth is None:
            raise InputError("OracleTarget needs ground truth (a sim session)")
        aim_world = (self.contact_hand @ cam.hand_T_cam.matrix())[:3, 3]
        p_true = inverse(truth.world_T_hand @ cam.hand_T_cam.matrix()) @ np.r_[aim_world, 1.0]
        p_fk = inverse(world_T_hand_fk @ cam.hand_T_cam.matrix()) @ np.r_[aim_world, 1.0]
        if p_true[2] <= 0 or p_fk[2] <= 0:
            return None
        px = cam.project(p_true[None, :3])[0]
        if self.pixel_noise_px > 0:
            px = px + self.rng.normal(0, self.pixel_noise_px, 2)
        return px, float(p_fk[2])


@dataclass
class TrackedWindow:
    """What one tracking window recorded, by camera: frames with their FK hand pose and truth."""

    first: int
    last: int
    frames: dict[str, list[tuple[CameraFrame, np.ndarray, GroundTruth | None]]] = field(default_factory=dict)


@dataclass
class Correction:
    waypoint: int
    goal_before: np.ndarray
    goal_after: np.ndarray
    delta_world: np.ndarray
    cov_xy_m2: np.ndarray | None
    per_camera: dict[str, dict]


@dataclass
class ServoResult:
    final_position: np.ndarray
    target: np.ndarray | None
    corrections: list[Correction]

    @property
    def final_error_m(self) -> float:
        if self.target is None:
            return float("nan")
        return float(np.linalg.norm(self.final_position[:2] - self.target[:2]))


def _collect(records, window: TrackedWindow, exposure_of=None) -> None:
    """Each camera frame with the newest FK and, in a sim, the truth at its exposure (``exposure_of``
    maps a frame's camera and stamp to its exposure stamp; a real cell stamps frames on arrival)."""
    fk = None
    truths: dict[int, GroundTruth] = {}
    for rec in records:
        if isinstance(rec, RobotState):
            fk = rec.world_T_hand
        elif isinstance(rec, GroundTruth):
            truths[rec.stamp_ns] = rec
        elif isinstance(rec, CameraFrame) and fk is not None:
            exposure = rec.stamp_ns if exposure_of is None else exposure_of(rec.camera_id, rec.stamp_ns)
            window.frames.setdefault(rec.camera_id, []).append((rec, fk, truths.get(exposure)))


def undistort_pixel(px: np.ndarray, cam: CameraConfig) -> np.ndarray:
    """A pixel of the (distorted) image in the undistorted pinhole image of the same K."""
    if not np.any(cam.dist_coeffs):
        return np.asarray(px, dtype=np.float64)
    import cv2

    pts = np.asarray(px, dtype=np.float64).reshape(1, 1, 2)
    return cv2.undistortPoints(pts, cam.K, cam.dist_coeffs, P=cam.K).reshape(2)


class POECorrector:
    """Turns a tracked window into a world-frame goal correction with the chosen POE method."""

    def __init__(self, rig: RigConfig, method: Method, observer: TargetObserver, *,
                 paper_config: PaperPOEConfig | None = None, improved_config: ImprovedPOEConfig | None = None,
                 table_z_m: float = 0.0, improved_stride: int = IMPROVED_STRIDE,
                 paper_span_m: float | None = PAPER_SPAN_M, paper_max_scale: float | None = PAPER_MAX_SCALE):
        if method not in ("paper", "improved"):
            raise InputError(f"servo method must be 'paper' or 'improved', got {method!r}")
        self.rig, self.method, self.observer = rig, method, observer
        self.paper_config = paper_config or PaperPOEConfig()
        self.improved_config = improved_config or ImprovedPOEConfig()
        self.table_z_m = table_z_m
        self.improved_stride = improved_stride      # register every n-th frame of a window
        self.paper_span_m = paper_span_m            # None: every consecutive pair (see ``_paper_pairs``)
        if paper_max_scale is not None and not paper_max_scale > 1.0:
            raise InputError(f"paper_max_scale must be above 1 (or None: no bound), got {paper_max_scale!r}")
        self.paper_max_scale = paper_max_scale      # None: spans by travel alone

    def camera_correction(self, cam: CameraConfig, frames) -> tuple[CameraCorrection | None, dict]:
        return (self._paper if self.method == "paper" else self._improved)(cam, frames)

    def _correction_at(self, cam, frame, fk, truth, poe_px):
        seen = self.observer(cam, frame, fk, truth)
        if seen is None:
            return None
        goal_px, depth_m = seen
        world_R_cam = (fk @ cam.hand_T_cam.matrix())[:3, :3]
        return world_correction(camera_correction(goal_px, poe_px, cam.K, depth_m), world_R_cam), depth_m, world_R_cam

    def _paper_pairs(self, frames, cam: CameraConfig | None = None) -> list[tuple[int, int]]:
        """The frame pairs Algorithm 1 runs on: the window cut into non-overlapping spans of about
        ``paper_span_m`` of travel (one span when it is shorter), or every consecutive pair when None.
        With ``cam`` and ``paper_max_scale``, more and shorter spans where a span of that travel would
        change the camera-to-table range by more than that ratio: the spans then share the window's range
        change equally, geometrically.

        The paper's table falls like 1/window (284 → 19 px from 1 to 10 cm), as a POE taken across the
        window would. Per-pair POEs at a few mm of travel are pushed off the image by the play, and their
        correction has no such gain (33 mm median per pair, in 3 trials at 0.3° play; across 10 cm spans,
        20 trials at the calibrated 0.25°: 5.48 mm, and 5.03 mm with the scale bound). ``vtloc bench poe
        --paper-pairs`` measures both readings."""
        if self.paper_span_m is None:
            return list(pairwise(range(len(frames))))
        start = frames[0][1][:3, 3]
        travel = np.array([float(np.linalg.norm(fk[:3, 3] - start)) for _, fk, _ in frames])
        # The window cut into the nearest whole number of equal spans, so no frames are left over.
        n = max(1, round(travel[-1] / self.paper_span_m))
        edges = [int(np.argmin(np.abs(travel - k * travel[-1] / n))) for k in range(n + 1)]
        if cam is not None and self.paper_max_scale is not None:
            ranges = np.array([(fk @ cam.hand_T_cam.matrix())[2, 3] - self.table_z_m for _, fk, _ in frames])
            if ranges.min() > 0:
                log_change = float(np.log(ranges[0] / ranges[-1]))
                n_scale = int(np.ceil(log_change / np.log(self.paper_max_scale) - 1e-9))
                if n_scale > n:
                    targets = ranges[0] * np.exp(-log_change * np.arange(n_scale + 1) / n_scale)
                    edges = [int(np.argmin(np.abs(ranges - r))) for r in targets]
        return [(a, b) for a, b in pairwise(edges) if b > a]

    def _paper(self, cam, frames):
        deltas = []
        pairs = self._paper_pairs(frames, cam)
        for (f0, fk0, t0), (f1, _, _) in ((frames[a], frames[b]) for a, b in pairs):
            h = estimate_poe_paper(f0.rgb, f1.rgb, stamp0_ns=f0.stamp_ns, stamp1_ns=f1.stamp_ns,
                                   camera_id=cam.name, config=self.paper_config)
            if h.valid:
                c = self._correction_at(cam, f0, fk0, t0, undistort_pixel(h.poe_px, cam))
                if c is not None:
                    deltas.append(c[0][:2])
        diag = {"pairs": len(pairs), "valid_pairs": len(deltas)}
        if not deltas:
            return None, diag
        d = np.array(deltas)
        cov = (np.cov(d.T) if len(d) > 2 else np.eye(2) * 1e-2) / len(d) + 1e-8 * np.eye(2)
        return CameraCorrection(cam.name, np.r_[d.mean(axis=0), 0.0], cov), diag

    def _improved(self, cam, frames):
        wf = []
        for f, fk, _ in frames:
            world_T_cam = fk @ cam.hand_T_cam.matrix()
            normal_cam = world_T_cam[:3, :3].T @ WORLD_UP
            range_m = float(world_T_cam[2, 3] - self.table_z_m)
            wf.append(WindowFrame(f.rgb, f.stamp_ns, float(-fk[2, 3]), range_m, normal_cam))
        line = improved_line(wf, cam.K, cam.name, dist_coeffs=cam.dist_coeffs, stride=self.improved_stride,
                             config=self.improved_config, reference="middle")
        h = line.heading
        diag = {"valid": bool(h.valid), "reason": h.reason}
        if not h.valid:
            return None, diag
        f_ref, fk_ref, t_ref = frames[line.reference]
        c = self._correction_at(cam, f_ref, fk_ref, t_ref, h.poe_px)
        if c is None:
            return None, {**diag, "reason": "goal not seen"}
        delta, depth_m, world_R_cam = c
        # The reference frame's camera sits off the fitted path by its play; aim from the path instead.
        delta = delta - world_correction(line.offset_m, world_R_cam)
        cov = correction_covariance(h.cov_px2, cam.K, depth_m, world_R_cam) + 1e-10 * np.eye(2)
        diag.update(poe_px=h.poe_px.tolist(), poe_sigma_px=np.sqrt(np.diag(h.cov_px2)).tolist())
        return CameraCorrection(cam.name, delta, cov), diag

    def correct(self, window: TrackedWindow, goal: np.ndarray) -> Correction:
        per_camera, corrections = {}, []
        for cam in self.rig.cameras:
            frames = window.frames.get(cam.name, [])
            if len(frames) < 2:
                per_camera[cam.name] = {"reason": f"{len(frames)} frames"}
                continue
            c, diag = self.camera_correction(cam, frames)
            per_camera[cam.name] = diag
            if c is not None:
                corrections.append(c)
                diag["delta_world_m"] = c.delta_world[:2].tolist()
        if not corrections:
            log.warning("waypoint %d: no camera gave a correction; keeping the goal", window.last)
            return Correction(window.last, goal, goal, np.zeros(3), None, per_camera)
        if self.method == "paper":
            # The paper combines its cameras' corrections without saying how: a plain mean. Weights from the
            # scatter of 2-4 spans per camera would be noise (a 2×2 sample covariance of 4 points). Over 40
            # trials the two give the same median (5.41 against 5.45 mm).
            delta = np.mean([c.delta_world for c in corrections], axis=0)
            cov = sum(c.cov_xy_m2 for c in corrections) / len(corrections) ** 2
        else:
            delta = combine(corrections)
            cov = np.linalg.inv(sum(np.linalg.inv(c.cov_xy_m2) for c in corrections))
        return Correction(window.last, goal, goal + delta, delta, cov, per_camera)


GoalHook = Callable[[int, np.ndarray, np.ndarray | None, TrackedWindow | None], np.ndarray]


def run_servo(world, corrector: POECorrector, schedule: ServoSchedule = ServoSchedule(), *,
              initial_goal=None, goal_hook: GoalHook | None = None) -> ServoResult:
    """Drive ``world`` through the schedule, correcting the goal at the end of each tracking window."""
    goal = np.asarray(initial_goal if initial_goal is not None else world.initial_goal, dtype=np.float64)
    corrections = []
    for first, last in schedule.windows:
        world.tracking = False
        world.advance(first)
        world.tracking = True
        window = TrackedWindow(first, last)
        _collect(world.advance(last), window, getattr(world, "exposure_of", None))
        world.tracking = False
        c = corrector.correct(window, goal)
        new_goal = c.goal_after if goal_hook is None else goal_hook(last, c.goal_after, c.cov_xy_m2, window)
        c.goal_after = np.asarray(new_goal, dtype=np.float64)
        log.info("waypoint %d: goal corrected by %s m", last, np.round(c.goal_after - goal, 4).tolist())
        goal = c.goal_after
        corrections.append(c)
        world.replan(goal, from_waypoint=last)
    if goal_hook is not None:
        for k in schedule.hook_replans:
            world.advance(k)
            new_goal = np.asarray(goal_hook(k, goal, None, None), dtype=np.float64)
            corrections.append(Correction(k, goal, new_goal, new_goal - goal, None, {"hook_only": True}))
            log.info("waypoint %d: goal replanned by %s m", k, np.round(new_goal - goal, 4).tolist())
            goal = new_goal
            world.replan(goal, from_waypoint=k)
    world.advance(schedule.final_waypoint)
    return ServoResult(final_true_position(world), world_target(world), corrections)


def final_true_position(world) -> np.ndarray:
    """The true TCP position (with play) of a planar or sim world."""
    if hasattr(world, "final_position"):
        return world.final_position()
    return np.asarray(world.motion.current_true[:3, 3], dtype=np.float64).copy()


def world_target(world) -> np.ndarray | None:
    """The true contact point the approach should reach (sim worlds only)."""
    for name in ("target_world_xyz", "contact_world"):
        if getattr(world, name, None) is not None:
            return np.asarray(getattr(world, name), dtype=np.float64)
    return None
