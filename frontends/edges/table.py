"""The table the object rests on, as a check on edge poses.

An outline alone cannot tell the object from another one of the same size and shape beside it: a box on
the table whose top looks like a circuit board from above fits the board's outline as well as the board
does. What tells them apart is the table: the object rests on it, so the lowest point of a right pose lies
on the table plane, and a pose fitted to the top of a 3 cm box floats 3 cm above it.

``TablePlane`` is the table in the camera frame (its upward normal ``up_cam``, known from kinematics, and
the camera's height above it); ``rest_gap_m`` is how far a pose's lowest point lies above (positive) or
below the plane. The tolerance is the caller's: it must cover what makes the camera's height and the
pose's range wrong in a real cell (hand-eye, focal length, depth bias, stamp latency), which grows with
range.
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

    def __post_init__(self):
        up = np.asarray(self.up_cam, dtype=np.float64)
        norm = float(np.linalg.norm(up)) if up.shape == (3,) else 0.0
        if not (np.all(np.isfinite(up)) and norm > 0):
            raise InputError(f"TablePlane.up_cam must be a finite, non-zero 3-vector, got {self.up_cam!r}")
        for name in ("height_m", "tolerance_m"):
            if not np.isfinite(getattr(self, name)):
                raise InputError(f"TablePlane.{name} must be finite, got {getattr(self, name)!r}")
        if self.tolerance_m <= 0:
            raise InputError(f"TablePlane.tolerance_m must be positive, got {self.tolerance_m!r}")
        object.__setattr__(self, "up_cam", up / norm)

    @classmethod
    def from_world(cls, world_T_cam: np.ndarray, table_z_m: float, tolerance_m: float) -> TablePlane:
        """The horizontal table at world height ``table_z_m`` seen from ``world_T_cam`` (world z up)."""
        T = np.asarray(world_T_cam, dtype=np.float64)
        return cls(T[2, :3].copy(), float(T[2, 3] - table_z_m), float(tolerance_m))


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


def rest_gap_m(mesh: trimesh.Trimesh, cam_T_obj: np.ndarray, table: TablePlane) -> float:
    """How far the lowest point of ``mesh`` at ``cam_T_obj`` lies above the table (negative: below it)."""
    T = np.asarray(cam_T_obj, dtype=np.float64)
    p = support_points(mesh) @ T[:3, :3].T + T[:3, 3]
    return float((p @ table.up_cam).min() + table.height_m)


def off_table(mesh: trimesh.Trimesh, cam_T_obj: np.ndarray, table: TablePlane | None) -> str:
    """Why ``cam_T_obj`` cannot be the object resting on ``table`` ('' if it can, or without a table)."""
    if table is None:
        return ""
    gap = rest_gap_m(mesh, cam_T_obj, table)
    if abs(gap) <= table.tolerance_m:
        return ""
    where = "above" if gap > 0 else "below"
    return f"lowest point {1e3 * abs(gap):.0f} mm {where} the table (tolerance {1e3 * table.tolerance_m:.0f} mm)"
