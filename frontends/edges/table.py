"""The table the object rests on, as a check on edge poses.

An outline alone cannot tell the object from another one of the same size and shape beside it: a box on
the table whose top looks like a circuit board from above fits the board's outline as well as the board
does. What tells them apart is the table: the object rests on it, so the lowest point of a right pose lies
on the table plane, and a pose fitted to the top of a 3 cm box floats 3 cm above it.

``TablePlane`` is the table in the camera frame (its upward normal ``up_cam``, known from kinematics, and
the camera's height above it); ``rest_gap_m`` is how far a pose's lowest point lies above (positive) or
below the plane. The tolerance is the caller's: it must cover what makes the camera's height and the
pose's range wrong in a real cell (hand-eye, focal length, depth bias, stamp latency), which grows with
range. A pose with a covariance is also allowed ``sigmas`` of its own standard deviation of that gap
(``rest_gap_sigma_m``), added in quadrature: an edge fit's range along the optical axis is its weakest
direction, and for a small part at half a metre it alone can be off by centimetres, which must not read
as a look-alike's top.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import trimesh

from vtloc.frontends.core.errors import InputError


@dataclass(frozen=True)
class TablePlane:
    """The table in a camera frame: a point p (m, camera frame) lies ``up_cam · p + height_m`` above it."""

    up_cam: np.ndarray        # unit upward normal of the table, camera frame
    height_m: float           # the camera's height above the table
    tolerance_m: float        # a pose whose lowest point is farther from the plane than this is off the table
    sigmas: float = 0.0       # plus this many of the pose's own σ of that gap, in quadrature (0: none)

    def __post_init__(self):
        up = np.asarray(self.up_cam, dtype=np.float64)
        norm = float(np.linalg.norm(up)) if up.shape == (3,) else 0.0
        if not (np.all(np.isfinite(up)) and norm > 0):
            raise InputError(f"TablePlane.up_cam must be a finite, non-zero 3-vector, got {self.up_cam!r}")
        for name in ("height_m", "tolerance_m", "sigmas"):
            if not np.isfinite(getattr(self, name)):
                raise InputError(f"TablePlane.{name} must be finite, got {getattr(self, name)!r}")
        if self.tolerance_m <= 0:
            raise InputError(f"TablePlane.tolerance_m must be positive, got {self.tolerance_m!r}")
        if self.sigmas < 0:
            raise InputError(f"TablePlane.sigmas must not be negative, got {self.sigmas!r}")
        object.__setattr__(self, "up_cam", up / norm)

    @classmethod
    def from_world(cls, world_T_cam: np.ndarray, table_z_m: float, tolerance_m: float,
                   sigmas: float = 0.0) -> TablePlane:
        """The horizontal table at world height ``table_z_m`` seen from ``world_T_cam`` (world z up)."""
        T = np.asarray(world_T_cam, dtype=np.float64)
        return cls(T[2, :3].copy(), float(T[2, 3] - table_z_m), float(tolerance_m), float(sigmas))


_hulls: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def support_points(mesh: trimesh.Trimesh) -> np.ndarray:
    """The points that can be a mesh's lowest in some pose: its convex hull's vertices (cached per mesh)."""
    hit = _hulls.get(mesh)
    if hit is None:
        try:
            hit = np.asarray(mesh.convex_hull.vertices, dtype=np.float64)
        except Exception:   # a degenerate (flat) mesh has no 3-D hull: every vertex is a candidate
            hit = np.asarray(mesh.vertices, dtype=np.float64)
        _hulls[mesh] = hit
    return hit


def _lowest(mesh: trimesh.Trimesh, cam_T_obj: np.ndarray, table: TablePlane) -> tuple[np.ndarray, float]:
    """The support point (object frame) lowest above ``table`` at ``cam_T_obj``, and its height."""
    T = np.asarray(cam_T_obj, dtype=np.float64)
    points = support_points(mesh)
    heights = (points @ T[:3, :3].T + T[:3, 3]) @ table.up_cam + table.height_m
    i = int(np.argmin(heights))
    return points[i], float(heights[i])


def rest_gap_m(mesh: trimesh.Trimesh, cam_T_obj: np.ndarray, table: TablePlane) -> float:
    """How far the lowest point of ``mesh`` at ``cam_T_obj`` lies above the table (negative: below it)."""
    return _lowest(mesh, cam_T_obj, table)[1]


def rest_gap_sigma_m(mesh: trimesh.Trimesh, cam_T_obj: np.ndarray, cov: np.ndarray, table: TablePlane) -> float:
    """The standard deviation of ``rest_gap_m`` for a pose with covariance ``cov`` (6×6, right perturbation
    cam_T_obj·Exp(ξ), ξ = [ω, v]), to first order with the lowest point held: the gap of point p moves by
    n·(ω × p + v), n the table normal in the object frame, so its gradient is [p × n, n]."""
    return _gap_sigma(_lowest(mesh, cam_T_obj, table)[0], cam_T_obj, cov, table)


def _gap_sigma(lowest_obj: np.ndarray, cam_T_obj: np.ndarray, cov, table: TablePlane) -> float:
    cov = np.asarray(cov, dtype=np.float64)
    if cov.shape != (6, 6) or not np.all(np.isfinite(cov)):
        raise InputError(f"rest_gap_sigma_m: cov must be a finite 6x6 matrix, got shape {cov.shape}")
    n = np.asarray(cam_T_obj, dtype=np.float64)[:3, :3].T @ table.up_cam
    g = np.concatenate([np.cross(lowest_obj, n), n])
    return float(np.sqrt(max(float(g @ cov @ g), 0.0)))


def off_table(mesh: trimesh.Trimesh, cam_T_obj: np.ndarray, table: TablePlane | None,
              cov: np.ndarray | None = None) -> str:
    """Why ``cam_T_obj`` cannot be the object resting on ``table`` ('' if it can, or without a table).
    With the pose's ``cov``, the tolerance grows by ``table.sigmas`` of the gap's own σ, in quadrature."""
    if table is None:
        return ""
    lowest, gap = _lowest(mesh, cam_T_obj, table)
    tolerance = table.tolerance_m
    if cov is not None and table.sigmas > 0:
        tolerance = float(np.hypot(tolerance, table.sigmas * _gap_sigma(lowest, cam_T_obj, cov, table)))
    if abs(gap) <= tolerance:
        return ""
    where = "above" if gap > 0 else "below"
    return f"lowest point {1e3 * abs(gap):.0f} mm {where} the table (tolerance {1e3 * tolerance:.0f} mm)"
