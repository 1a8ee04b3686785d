"""POE over non-overlapping windows of hand travel.

The paper averages its per-pair POEs over each window (``paper_window`` via ``average_headings``). The
improved form chains instead. Flow breaks beyond a scale change of about 1.2× between two frames, so each
frame is registered by flow to a keyframe no more than ``max_scale`` (default 1.1) away in range, and the
plane homographies are chained back to the window's first frame (direct flow across a short gap does not
accumulate per-pair flow noise). Each chained homography, decomposed with the known table normal, gives
that frame's camera centre in the first frame; the heading is the line fitted through the centres.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from vtloc.frontends.core.measurements import Heading
from vtloc.frontends.poe.improved import (
    ImprovedPOEConfig,
    pair_motion,
    refine_with_known_normal,
    rotation_from_homography,
)

log = logging.getLogger(__name__)


@dataclass
class WindowFrame:
    """One camera frame with what kinematics says about it."""

    image: np.ndarray
    stamp_ns: int
    travel_m: float                     # cumulative hand travel since the start of the approach
    range_m: float                      # distance to the table along the optical axis (kinematics)
    normal_cam: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))  # table normal


def split_windows(travel_m: Sequence[float], window_m: float) -> list[tuple[int, int]]:
    """Non-overlapping (first, last) frame indices, each spanning at least ``window_m`` of travel."""
    if not window_m > 0:
        raise ValueError(f"window_m: must be positive, got {window_m}")
    travel = np.asarray(travel_m, dtype=np.float64)
    windows, start = [], 0
    for i in range(1, len(travel)):
        if travel[i] - travel[start] >= window_m - 1e-9:
            windows.append((start, i))
            start = i
    return windows


def average_headings(headings: Sequence[Heading], method: str = "paper") -> Heading:
    """The paper's window average: the mean of the valid POEs; covariance of the mean of the spread."""
    if not headings:
        raise ValueError("average_headings: no headings")
    s0, s1, cam = headings[0].stamp0_ns, headings[-1].stamp1_ns, headings[0].camera_id
    valid = [h for h in headings if h.valid]
    if not valid:
        reasons = sorted({h.reason for h in headings})
        return Heading.invalid(s0, s1, cam, method, f"no valid pair in the window ({'; '.join(reasons)})")
    pts = np.array([h.poe_px for h in valid])
    mean_cov = np.mean([h.cov_px2 for h in valid], axis=0)
    cov = (np.cov(pts.T) if len(valid) > 1 else np.zeros((2, 2))) / len(valid) + mean_cov / len(valid)
    return Heading(s0, s1, cam, pts.mean(axis=0), 0.5 * (cov + cov.T), True, method)


def _camera_centre_from_homography(H: np.ndarray, K: np.ndarray, normal: np.ndarray, grid: np.ndarray):
    """Camera j's centre in frame-0 coordinates (units of frame 0's plane distance), c = −Rᵀu, and
    ``camj_R_cam0``."""
    ph = np.column_stack([grid, np.ones(len(grid))]) @ H.T
    R, u, _ = rotation_from_homography(H, K, normal)
    R, u, *_ = refine_with_known_normal(grid, ph[:, :2] / ph[:, 2:3], K, normal, R, u)
    return -R.T @ u, R


@dataclass
class HeadingLine:
    """The improved window result: the POE plus the fitted line of camera centres.

    Both are expressed in the camera frame of ``frames[reference]`` (the heading's ``stamp0_ns``).
    ``offset_m`` is the vector from that frame's camera centre to the nearest point of the fitted line,
    in metres (the plane distance taken as the first frame's ``range_m``): the part of that frame's
    position that is play, not path.
    """

    heading: Heading
    direction: np.ndarray | None = None
    offset_m: np.ndarray | None = None
    reference: int = 0


def improved_window(frames: Sequence[WindowFrame], K: np.ndarray, camera_id: str, *, dist_coeffs=None,
                    max_scale: float = 1.1, stride: int = 1,
                    config: ImprovedPOEConfig | None = None) -> Heading:
    """The improved POE over frames[0] → frames[-1] (see ``improved_line``)."""
    return improved_line(frames, K, camera_id, dist_coeffs=dist_coeffs, max_scale=max_scale, stride=stride,
                         config=config).heading


def improved_line(frames: Sequence[WindowFrame], K: np.ndarray, camera_id: str, *, dist_coeffs=None,
                  max_scale: float = 1.1, stride: int = 1, config: ImprovedPOEConfig | None = None,
                  reference: str = "first", pivot_cam_m=None) -> HeadingLine:
    """The improved POE over frames[0] → frames[-1]: a line fitted through the chained camera centres.

    Every ``stride``-th frame is registered to the current keyframe by flow (a new keyframe starts when
    the range ratio would pass ``max_scale``) and its plane homography chained to frame 0. Decomposed with
    the known normal, each gives the camera centre in frame 0. The heading is the direction of the line
    through those centres, so the unmeasured wrist play, which moves each frame's camera by a fraction of
    a millimetre, averages out instead of tilting a two-point chord. Its covariance comes from the
    scatter about the line. ``reference="middle"`` expresses the result in the registered frame nearest
    the middle of the window, where the fitted line is best determined (a servo extrapolates from there).

    ``pivot_cam_m`` (the wrist's play pivot in the camera frame, metres) fits the line through the pivot's
    positions instead: the play turns the hand about that point, so each frame's measured rotation
    says how far the play moved its camera (rotation × lever), and the pivot's path is the hand's
    commanded one. Its POE then predicts where the hand is going, which over 1 cm the camera's own
    jittered path does not (8 sim descents at 0.25° play, 1 cm windows: 4.4 px spread against 34 px
    for the camera line; 10 cm: 4.2/3.6 against 5.5/4.4 px). ``offset_m`` is then the
    reference frame's pivot to that line.
    """
    if reference not in ("first", "middle"):
        raise ValueError(f"reference: must be 'first' or 'middle', got {reference!r}")
    method = "improved"
    config = config or ImprovedPOEConfig()
    K = np.asarray(K, dtype=np.float64)
    if len(frames) < 2:
        raise ValueError(f"improved_window: need at least 2 frames, got {len(frames)}")
    s0, s1 = frames[0].stamp_ns, frames[-1].stamp_ns
    picks = [*range(stride, len(frames) - 1, max(1, stride)), len(frames) - 1]
    normal = frames[0].normal_cam
    h, w = frames[0].image.shape[:2]
    vs, us = np.mgrid[0:h:16, 0:w:16]
    grid = np.column_stack([us.ravel(), vs.ravel()]).astype(np.float64)
    key, H_key = 0, np.eye(3)                       # keyframe index and its homography from frame 0
    prev, H_prev = 0, np.eye(3)
    centres, rotations, indices, last_cov = [np.zeros(3)], [np.eye(3)], [0], None
    for j in picks:
        r_key, r_j = frames[key].range_m, frames[j].range_m
        if max(r_key, r_j) / max(min(r_key, r_j), 1e-9) > max_scale and prev != key:
            key, H_key = prev, H_prev               # flow breaks at large scale change: re-key
        m = pair_motion(frames[key].image, frames[j].image, K, table_normal_cam0=frames[key].normal_cam,
                        dist_coeffs=dist_coeffs, config=config)
        if not m.valid or m.homography is None:
            return HeadingLine(Heading.invalid(s0, s1, camera_id, method,
                                               f"frames {key}->{j}: {m.reason or 'no homography'}"))
        prev, H_prev = j, m.homography @ H_key
        try:
            c, R = _camera_centre_from_homography(H_prev, K, normal, grid)
        except (np.linalg.LinAlgError, cv2.error) as exc:
            return HeadingLine(Heading.invalid(s0, s1, camera_id, method, f"frame {j}: decomposition failed: {exc}"))
        centres.append(c)
        rotations.append(R)
        indices.append(j)
        last_cov = m.cov_px2
    C = np.array(centres)
    if pivot_cam_m is not None:
        # centres are in units of frame 0's plane distance; the pivot sits at a fixed point of every camera
        # (camera j's point q is c_j + R_jᵀ q in frame 0); shifted so that frame 0's pivot is the origin
        pivot = np.asarray(pivot_cam_m, dtype=np.float64).reshape(3)
        C = C * frames[0].range_m + np.array([R.T @ pivot for R in rotations])
        C = (C - C[0]) / frames[0].range_m
    if len(C) == 2:                                 # a single pair: its own derotated POE and covariance
        p = K @ C[1]
        if abs(p[2]) < 1e-12:
            return HeadingLine(Heading.invalid(s0, s1, camera_id, method, "motion is parallel to the image plane"))
        return HeadingLine(Heading(s0, s1, camera_id, p[:2] / p[2], last_cov, True, method),
                           C[1] / np.linalg.norm(C[1]), np.zeros(3), 0)
    centred = C - C.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    direction = vt[0] * np.sign(vt[0] @ (C[-1] - C[0]))
    r = 0 if reference == "first" else int(np.argmin(np.abs(np.array(indices) - indices[-1] / 2)))
    R_ref = rotations[r]
    dir_ref = R_ref @ direction
    p = K @ dir_ref
    if abs(p[2]) < 1e-9 * np.linalg.norm(p):
        return HeadingLine(Heading.invalid(s0, s1, camera_id, method, "motion is parallel to the image plane"))
    poe = p[:2] / p[2]
    cov = _line_direction_pixel_cov(K, dir_ref, centred @ R_ref.T, vt @ R_ref.T, last_cov)
    mean = C.mean(axis=0)
    nearest = mean + ((C[r] - mean) @ direction) * direction
    offset_m = R_ref @ (nearest - C[r]) * frames[0].range_m
    heading = Heading(frames[indices[r]].stamp_ns, s1, camera_id, poe, cov, True, method)
    return HeadingLine(heading, dir_ref, offset_m, indices[r])


def _line_direction_pixel_cov(K, direction, centred, vt, pair_cov) -> np.ndarray:
    """Pixel covariance of the POE of a fitted line: σ⊥² / Σ s² per perpendicular axis, projected."""
    n = len(centred)
    along = centred @ vt[0]
    perp = centred - np.outer(along, vt[0])
    sigma2 = float(np.sum(perp**2) / max(2 * (n - 2), 1))
    var_dir = sigma2 / max(float(np.sum(along**2)), 1e-18)
    cov_dir = var_dir * (np.outer(vt[1], vt[1]) + np.outer(vt[2], vt[2]))
    p = K @ direction
    # d/dd of π(K d) = (1/p_z) [I₂ | −π] K
    pi = p[:2] / p[2]
    J = (np.hstack([np.eye(2), -pi[:, None]]) @ K) / p[2]
    cov = J @ cov_dir @ J.T
    floor = 0.25 if pair_cov is None else 0.25 * float(np.min(np.linalg.eigvalsh(pair_cov))) / n
    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    cov = (vecs * np.maximum(vals, max(floor, 1e-3))) @ vecs.T
    return 0.5 * (cov + cov.T)
