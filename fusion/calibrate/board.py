"""ChArUco board detection and per-frame board poses.

``BoardDetector`` finds the board's corners in an RGB frame (OpenCV's ``CharucoDetector``) and
``solve_view`` turns them into ``cam_T_board`` by PnP (IPPE for the planar board, then Levenberg-Marquardt)
with the frame's reprojection residuals; a corner whose residual is far beyond the frame's own spread
(a corner next to an occluder, a marker misread) is dropped and the pose solved again.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from vtloc.frontends.core.charuco import BoardSpec
from vtloc.frontends.core.poses import make_pose

log = logging.getLogger(__name__)

MIN_CORNERS = 6          # fewer corners than this make no usable view
CORNER_OUTLIER_PX = 1.5  # and at least 4 robust sigmas: a corner farther off is dropped


@dataclass
class Detection:
    """The board corners found in one frame: ChArUco ids and their pixels (M×2)."""

    stamp_ns: int
    camera: str
    ids: np.ndarray
    pixels: np.ndarray


@dataclass
class BoardView:
    """One frame's board pose by PnP: ``cam_T_board``, the corners kept and their residuals (px)."""

    detection: Detection
    cam_T_board: np.ndarray
    ids: np.ndarray
    pixels: np.ndarray
    residuals_px: np.ndarray      # M×2, predicted − measured

    @property
    def rms_px(self) -> float:
        return float(np.sqrt(np.mean(np.sum(self.residuals_px**2, axis=1))))


class BoardDetector:
    """Detects one board; ``detect`` returns None when fewer than ``MIN_CORNERS`` corners are found."""

    def __init__(self, spec: BoardSpec):
        self.spec = spec
        self.board = spec.cv_board()
        self.corners_m = spec.corners_m()
        self._detector = cv2.aruco.CharucoDetector(self.board)

    def detect(self, rgb: np.ndarray, stamp_ns: int, camera: str) -> Detection | None:
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        corners, ids, _marker_corners, _marker_ids = self._detector.detectBoard(gray)
        if ids is None or len(ids) < MIN_CORNERS:
            return None
        ids = ids.ravel().astype(np.int64)
        pixels = corners.reshape(-1, 2).astype(np.float64)
        if self.board.checkCharucoCornersCollinear(ids.reshape(-1, 1).astype(np.int32)):
            return None
        return Detection(int(stamp_ns), camera, ids, pixels)


def _pnp(obj: np.ndarray, px: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray | None:
    ok, rvecs, tvecs, _err = cv2.solvePnPGeneric(obj, px, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok or not len(rvecs):
        return None
    rvec, tvec = cv2.solvePnPRefineLM(obj, px, K, dist, rvecs[0].copy(), tvecs[0].copy())
    T = make_pose(cv2.Rodrigues(rvec)[0], tvec.ravel())
    return T if T[2, 3] > 0 else None


def solve_view(detection: Detection, corners_m: np.ndarray, K: np.ndarray, dist: np.ndarray) -> BoardView | None:
    """The board pose of one detection, with far-off corners dropped once; None when PnP fails."""
    ids, px = detection.ids, detection.pixels
    for _ in range(2):
        obj = corners_m[ids]
        T = _pnp(obj, px, K, dist)
        if T is None:
            return None
        proj, _ = cv2.projectPoints(obj, cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], K, dist)
        res = proj.reshape(-1, 2) - px
        r = np.linalg.norm(res, axis=1)
        sigma = 1.4826 * np.median(r) + 1e-9
        keep = r < max(CORNER_OUTLIER_PX, 4 * sigma)
        if keep.all() or keep.sum() < MIN_CORNERS:
            break
        ids, px = ids[keep], px[keep]
    return BoardView(detection, T, ids, px, res)
