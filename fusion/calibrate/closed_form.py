"""Closed-form hand-eye starts: OpenCV's ``calibrateHandEye`` methods, compared on the views.

Each method solves AX = XB from the hand poses (forward kinematics) and the board poses (PnP) of the
views. Their answers differ by how they weigh rotation against translation and how they treat noise; the
one whose answer makes the board stand stillest in the world (every view's ``world_T_board =
FK · X · cam_T_board⁻¹``, scattered least about their mean, corners' spread in mm) starts the refinement.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from vtloc.frontends.core.poses import make_pose

log = logging.getLogger(__name__)

METHODS = {"tsai": cv2.CALIB_HAND_EYE_TSAI, "park": cv2.CALIB_HAND_EYE_PARK, "horaud": cv2.CALIB_HAND_EYE_HORAUD,
           "andreff": cv2.CALIB_HAND_EYE_ANDREFF, "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS}


@dataclass
class ClosedForm:
    """One method's ``hand_T_cam`` and how still it makes the board (RMS corner scatter, mm)."""

    method: str
    hand_T_cam: np.ndarray | None
    board_scatter_mm: float
    error: str | None = None


def mean_pose(poses: list[np.ndarray]) -> np.ndarray:
    """The chordal mean rotation (SVD of the summed rotations) and the mean translation."""
    R = np.sum([P[:3, :3] for P in poses], axis=0)
    U, _, Vt = np.linalg.svd(R)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return make_pose(U @ D @ Vt, np.mean([P[:3, 3] for P in poses], axis=0))


def board_scatter_mm(hand_T_cam: np.ndarray, world_T_hand: list[np.ndarray], cam_T_board: list[np.ndarray],
                     corners_m: np.ndarray) -> tuple[float, np.ndarray]:
    """RMS distance (mm) of the board's corners, as each view places them, from their mean placement."""
    boards = [H @ hand_T_cam @ Z for H, Z in zip(world_T_hand, cam_T_board)]
    mean = mean_pose(boards)
    pts = np.c_[corners_m, np.ones(len(corners_m))].T
    ref = (mean @ pts)[:3]
    d2 = [np.sum(((B @ pts)[:3] - ref) ** 2, axis=0).mean() for B in boards]
    return 1e3 * float(np.sqrt(np.mean(d2))), mean


def closed_forms(world_T_hand: list[np.ndarray], cam_T_board: list[np.ndarray], corners_m: np.ndarray | None,
                 methods: tuple[str, ...] = tuple(METHODS)) -> list[ClosedForm]:
    """Every OpenCV method (or those named) on the same views, best (stillest board) first; without
    ``corners_m`` they are not scored."""
    R_g = [H[:3, :3] for H in world_T_hand]
    t_g = [H[:3, 3].reshape(3, 1) for H in world_T_hand]
    R_t = [Z[:3, :3] for Z in cam_T_board]
    t_t = [Z[:3, 3].reshape(3, 1) for Z in cam_T_board]
    out = []
    for name in methods:
        flag = METHODS[name]
        try:
            R, t = cv2.calibrateHandEye(R_g, t_g, R_t, t_t, method=flag)
            X = make_pose(R, t.ravel())
            if not np.all(np.isfinite(X)) or abs(np.linalg.det(R) - 1) > 1e-6:
                raise ValueError("not a rigid transform")
            scatter = 0.0 if corners_m is None else board_scatter_mm(X, world_T_hand, cam_T_board, corners_m)[0]
            out.append(ClosedForm(name, X, scatter))
        except (cv2.error, ValueError, np.linalg.LinAlgError) as exc:
            log.warning("calibrateHandEye %s failed: %s", name, exc)
            out.append(ClosedForm(name, None, float("inf"), str(exc)))
    return sorted(out, key=lambda c: c.board_scatter_mm)
