"""Stream latencies against the robot states: how late each camera's and the GelSight's stamps are.

A frame stamped t was exposed at t − τ. While the hand moves, the camera's pose seen through the board
(``world_T_board · cam_T_board⁻¹``, with the board and the mount from the hand-eye calibration) must match
forward kinematics at the exposure, ``FK(t − τ) · hand_T_cam``: ``camera_latency`` finds the τ that makes
them agree best over every moving frame (each frame's residual weighed by the per-frame noise the
hand-eye solve measured). Its σ is the sandwich over the session's moves (each move's gradient at τ̂
against the total curvature), so that the frames of one move, which share their errors, count as one.

The GelSight sees nothing until it touches: ``gelsight_latency`` uses the presses. The contact area
grows as the gel goes down and shrinks as it comes up; plotted against the depth forward kinematics gives
at t − τ, the two branches fall on one curve only at the true τ (at the wrong one they part by 2·v·Δτ).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.spatial.transform import Rotation

from vtloc.factors.calibration import FkTrack
from vtloc.frontends.core.errors import InputError
from vtloc.frontends.core.poses import adjoint, inverse
from vtloc.fusion.calibrate.board import BoardView

log = logging.getLogger(__name__)

SEARCH_MS = (-50.0, 400.0)
MOVING_MPS, MOVING_RADPS = 0.005, 0.02     # a frame counts as moving above either speed
MIN_MOVING_FRAMES = 20


@dataclass
class LatencyEstimate:
    stream: str
    latency_ms: float
    sigma_ms: float
    frames: int
    groups: int                             # moves (cameras) or touches (GelSight) it was estimated from
    per_group_ms: list[float]


def _scan(cost: Callable[[float], float], lo_ms: float, hi_ms: float, step_ms: float = 5.0) -> float:
    """The minimum of a 1-D cost: a grid, then Brent's method in the best cell."""
    grid = np.arange(lo_ms, hi_ms + step_ms / 2, step_ms)
    values = [cost(t) for t in grid]
    i = int(np.argmin(values))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    res = minimize_scalar(cost, bounds=(a, b), method="bounded", options={"xatol": 1e-3})
    return float(res.x)


def _sandwich_sigma(per_group: list[Callable[[float], float]], tau: float, h: float = 0.5) -> float:
    """σ of τ̂ (ms): the groups' gradients at τ̂ against their summed curvature (a cluster-robust σ)."""
    grads = [(f(tau + h) - f(tau - h)) / (2 * h) for f in per_group]
    curv = sum((f(tau + h) - 2 * f(tau) + f(tau - h)) / (h * h) for f in per_group)
    if curv <= 0:
        return float("inf")
    n = len(per_group)
    return float(np.sqrt(n / max(n - 1, 1) * np.sum(np.square(grads))) / curv)


class _Track:
    """Forward kinematics at many stamps at once (as ``FkTrack``: linear translation, geodesic rotation)."""

    def __init__(self, track: FkTrack):
        self.t = (track.stamps_ns - track.stamps_ns[0]).astype(np.float64)
        self.t0 = int(track.stamps_ns[0])
        self.R = track.poses[:, :3, :3]
        self.p = track.poses[:, :3, 3]
        self.rel = Rotation.from_matrix(np.einsum("nji,njk->nik", self.R[:-1], self.R[1:])).as_rotvec()

    def at(self, stamps_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = np.asarray(stamps_ns, dtype=np.float64) - self.t0
        i = np.clip(np.searchsorted(self.t, s, side="right") - 1, 0, len(self.t) - 2)
        w = ((s - self.t[i]) / (self.t[i + 1] - self.t[i]))[:, None]
        R = np.einsum("nij,njk->nik", self.R[i], Rotation.from_rotvec(w * self.rel[i]).as_matrix())
        return R, (1 - w) * self.p[i] + w * self.p[i + 1]


def camera_latency(name: str, views: list[BoardView], track: FkTrack, hand_T_cam: np.ndarray,
                   world_T_board: np.ndarray, sigma_frame_hand: np.ndarray,
                   exclude_ns: np.ndarray | None = None) -> LatencyEstimate:
    """The latency of one camera from its board views during the hand's moves (frames stamped near
    ``exclude_ns``, the GelSight's contact, are left out: a loaded wrist is not where FK says)."""
    Ad = adjoint(inverse(hand_T_cam))
    W = np.linalg.inv(Ad @ sigma_frame_hand @ Ad.T)
    fast = _Track(track)
    stamps, seen = [], []
    for v in views:
        t = v.detection.stamp_ns
        if not track.stamps_ns[0] + 0.4e9 <= t <= track.stamps_ns[-1]:
            continue
        if exclude_ns is not None and exclude_ns.size and np.min(np.abs(exclude_ns - t)) < 0.5e9:
            continue
        _T, V = track.at(t - 0.05e9)
        if np.linalg.norm(V[3:]) < MOVING_MPS and np.linalg.norm(V[:3]) < MOVING_RADPS:
            continue
        stamps.append(t)
        seen.append(world_T_board @ inverse(v.cam_T_board))
    if len(stamps) < MIN_MOVING_FRAMES:
        raise InputError(f"camera {name}: only {len(stamps)} board views while the hand moved (need "
                         f"{MIN_MOVING_FRAMES}); its latency needs the board seen during the moves")
    stamps = np.asarray(stamps, dtype=np.int64)
    seen = np.asarray(seen)
    Rx, tx = hand_T_cam[:3, :3], hand_T_cam[:3, 3]

    def frame_costs(tau_ms: float, idx: np.ndarray) -> np.ndarray:
        R, p = fast.at(stamps[idx] - 1e6 * tau_ms)
        Rc = R @ Rx
        pc = p + np.einsum("nij,j->ni", R, tx)
        rot = Rotation.from_matrix(np.einsum("nji,njk->nik", Rc, seen[idx, :3, :3])).as_rotvec()
        trans = np.einsum("nji,nj->ni", Rc, seen[idx, :3, 3] - pc)
        r = np.hstack([rot, trans])
        return np.einsum("ni,ij,nj->n", r, W, r)

    groups = np.array([_move_index(track, t) for t in stamps])
    members = [np.flatnonzero(groups == g) for g in np.unique(groups)]
    every = np.arange(len(stamps))
    tau = _scan(lambda t: float(frame_costs(t, every).sum()), *SEARCH_MS)
    per_group = [lambda t, m=m: float(frame_costs(t, m).sum()) for m in members]
    sigma = _sandwich_sigma(per_group, tau)
    per = [_scan(f, tau - 60, tau + 60, 2.0) for f in per_group]
    log.info("camera %s: latency %.2f ± %.2f ms from %d moving frames in %d moves", name, tau, sigma, len(stamps),
             len(members))
    return LatencyEstimate(name, tau, sigma, len(stamps), len(members), per)


def _move_index(track: FkTrack, stamp_ns: int) -> int:
    """Which move a stamp falls in: the number of still stretches before it (moves are between them)."""
    if not hasattr(track, "_still_starts"):
        from vtloc.fusion.calibrate.session import still_holds

        track._still_starts = np.array([h.end_ns for h in still_holds(track.stamps_ns, track.poses)])
    return int(np.searchsorted(track._still_starts, stamp_ns))


# ------------------------------------------------------------------------------------------- GelSight
@dataclass
class PressSignal:
    """One touch: its GelSight frames' stamps and contact areas, and the press axis (world) it moved along."""

    stamps_ns: np.ndarray
    areas_px: np.ndarray
    axis: np.ndarray


def gelsight_latency(presses: list[PressSignal], track: FkTrack) -> LatencyEstimate:
    """The GelSight's latency from the presses: the down and up branches of area against depth agree."""
    usable = [p for p in presses if (p.areas_px > 0).sum() >= 6]
    if len(usable) < 2:
        raise InputError(f"GelSight latency: {len(usable)} presses with enough contact frames (need 2); touch "
                         "at a steady speed, press and lift")

    def press_cost(p: PressSignal, tau_ms: float) -> float:
        on = p.areas_px > 0
        depth = np.array([float(track.at(t - 1e6 * tau_ms)[0][:3, 3] @ p.axis) for t in p.stamps_ns[on]])
        depth = 1e3 * (depth - depth.min())          # mm along the press
        a = p.areas_px[on].astype(np.float64) / max(float(p.areas_px.max()), 1.0)
        A = np.vander(depth, 3)
        coef, *_ = np.linalg.lstsq(A, a, rcond=None)
        return float(np.sum((A @ coef - a) ** 2))

    per_group = [lambda tau, p=p: 1e4 * press_cost(p, tau) for p in usable]
    tau = _scan(lambda t: sum(f(t) for f in per_group), *SEARCH_MS, step_ms=4.0)
    per = [_scan(f, tau - 40, tau + 40, 2.0) for f in per_group]
    sigma = float(np.std(per, ddof=1) / np.sqrt(len(per))) if len(per) > 1 else float("inf")
    frames = int(sum((p.areas_px > 0).sum() for p in usable))
    log.info("GelSight: latency %.2f ± %.2f ms from %d presses", tau, sigma, len(usable))
    return LatencyEstimate("gelsight", tau, sigma, frames, len(usable), per)


def press_signals(gel_stamps_ns: np.ndarray, gel_areas_px: np.ndarray, track: FkTrack,
                  min_area_px: int = 200, gap_frames: int = 3) -> list[PressSignal]:
    """The presses of a GelSight stream: runs of frames in contact (with a few frames either side), each with
    the tool axis forward kinematics had when it ended."""
    in_contact = gel_areas_px > min_area_px
    runs, i, n = [], 0, len(in_contact)
    while i < n:
        if not in_contact[i]:
            i += 1
            continue
        j = i
        while j < n and (in_contact[j] or (j + gap_frames < n and in_contact[j:j + gap_frames + 1].any())):
            j += 1
        runs.append((max(i - 2, 0), min(j + 2, n)))
        i = j
    out = []
    for a, b in runs:
        stamps = gel_stamps_ns[a:b]
        areas = np.where(gel_areas_px[a:b] > min_area_px, gel_areas_px[a:b], 0)
        mid, _ = track.at(float(stamps[len(stamps) // 2]))
        out.append(PressSignal(stamps, areas, mid[:3, 2]))
    return out
