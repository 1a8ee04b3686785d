"""The measured depth as a check on edge poses.

The table check (``table``) catches a fit to the top of a look-alike, which floats above the table. It
cannot catch a fit that lays the object flat on the table over a look-alike's footprint: a 3 mm board
fitted to the outline of a 35 mm box beside it rests on the table as a board should. The RGB-D camera's
depth tells them apart: where the fit puts the board's top face, the depth sees the box's top, 3 cm
higher.

Heights, not depths, are compared, because an edge fit's range along the optical axis is its weakest
direction (centimetres at a metre): ``DepthCheck.disagreement_m`` is the median, over the fitted object's
surface points that face the camera, of the height above the table that the depth sees at the point's
pixel minus the point's height above the fit's own lowest point. A range error moves the whole fit and
cancels; a look-alike does not. Only a surface seen higher than the fit's is a verdict (``disagrees``).
The median keeps a partial occlusion (a finger, a cable) or a concave part hiding some of the points from
deciding. A real depth camera's scale is off by a percent or two, so
the depth is first rescaled to the table it sees (``table_depth_scale``: the median ratio of measured to
predicted table depth over the image, where the object and clutter are a minority).

The depth may come from another camera than the edges (a colour-only camera beside the RGB-D one):
``depth_cam_T_cam`` then carries the fit into the depth's frame.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import trimesh

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.edges.table import TablePlane, support_points

SURFACE_POINTS = 1500         # area-uniform surface samples: enough for a median, cheap on a scan
MIN_POINTS = 20               # fewer visible points with depth than this: no verdict
FACING_COS = 0.3              # a face counts when it faces the camera at least this much

_surfaces: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def surface_points(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """Points spread evenly by area over the mesh, with their faces' normals (seeded; cached per mesh)."""
    hit = _surfaces.get(mesh)
    if hit is None:
        points, faces = trimesh.sample.sample_surface(mesh, SURFACE_POINTS, seed=0)
        hit = (np.asarray(points, dtype=np.float64), np.asarray(mesh.face_normals[faces], dtype=np.float64))
        _surfaces[mesh] = hit
    return hit


def table_depth_scale(K: np.ndarray, depth_m: np.ndarray, table: TablePlane, step_px: int = 8,
                      min_pixels: int = 200) -> float | None:
    """Median of measured over predicted depth where ``table`` (in the depth camera's frame) should be
    seen, on a grid of every ``step_px``-th pixel; None with fewer than ``min_pixels`` such pixels."""
    d = np.asarray(depth_m, dtype=np.float64)[::step_px, ::step_px]
    h, w = d.shape
    v, u = np.mgrid[0:h, 0:w] * step_px
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(u.shape)], axis=-1)
    down = rays @ table.up_cam
    with np.errstate(divide="ignore", invalid="ignore"):
        z = -table.height_m / down                  # the ray's depth where it meets the table
        ok = (down < -1e-6) & np.isfinite(d) & (d > 0) & (z > 0)
        if ok.sum() < min_pixels:
            return None
        return float(np.median(d[ok] / z[ok]))


@dataclass(frozen=True)
class DepthCheck:
    """A depth image (m, NaN or ≤ 0 where unknown) with its intrinsics ``K`` and the table in its frame,
    and the tolerance. ``depth_cam_T_cam`` is the fitting camera in the depth camera's frame (identity: the
    same camera); ``scale`` is measured over true depth (``table_depth_scale``)."""

    K: np.ndarray
    depth_m: np.ndarray
    table: TablePlane
    tolerance_m: float = 0.004        # at zero range
    tolerance_rel: float = 0.015      # per metre of range: depth noise and what the table's scale leaves
    depth_cam_T_cam: np.ndarray | None = None
    scale: float = 1.0

    def __post_init__(self):
        K, d = np.asarray(self.K, dtype=np.float64), np.asarray(self.depth_m)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise InputError(f"DepthCheck.K must be a finite 3x3 matrix, got shape {K.shape}")
        if d.ndim != 2:
            raise InputError(f"DepthCheck.depth_m must be an HxW image, got shape {d.shape}")
        if not isinstance(self.table, TablePlane):
            raise InputError(f"DepthCheck.table must be a TablePlane, got {type(self.table).__name__}")
        if not (np.isfinite(self.tolerance_m) and self.tolerance_m > 0
                and np.isfinite(self.tolerance_rel) and self.tolerance_rel >= 0):
            raise InputError(f"DepthCheck tolerances must be finite, tolerance_m > 0 and tolerance_rel >= 0, "
                             f"got {self.tolerance_m!r}, {self.tolerance_rel!r}")
        if not (np.isfinite(self.scale) and 0.5 < self.scale < 2.0):
            raise InputError(f"DepthCheck.scale must lie in (0.5, 2), got {self.scale!r}")
        T = np.eye(4) if self.depth_cam_T_cam is None else np.asarray(self.depth_cam_T_cam, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise InputError(f"DepthCheck.depth_cam_T_cam must be a finite 4x4 pose, got shape {T.shape}")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "depth_cam_T_cam", T)

    def disagreement_m(self, mesh: trimesh.Trimesh, cam_T_obj: np.ndarray) -> tuple[float, float] | None:
        """(median seen − fitted height above the table, median range) over the surface points the depth
        camera sees; None when too few of them have a measured depth. ``cam_T_obj``: the fitting camera's."""
        T = self.depth_cam_T_cam @ np.asarray(cam_T_obj, dtype=np.float64)
        up, K = self.table.up_cam, self.K
        centres, normals = surface_points(mesh)
        p = centres @ T[:3, :3].T + T[:3, 3]
        n = normals @ T[:3, :3].T
        z = p[:, 2]
        facing = (z > 1e-3) & (np.einsum("ij,ij->i", n, -p) > FACING_COS * np.linalg.norm(p, axis=1))
        if facing.sum() < MIN_POINTS:
            return None
        base = float(((support_points(mesh) @ T[:3, :3].T + T[:3, 3]) @ up).min())
        p, z = p[facing], z[facing]
        fitted_height = p @ up - base                  # above the fit's own lowest point: no range error
        u = np.round(p[:, 0] / z * K[0, 0] + K[0, 2]).astype(int)
        v = np.round(p[:, 1] / z * K[1, 1] + K[1, 2]).astype(int)
        h, w = self.depth_m.shape
        inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        measured = np.full(len(z), np.nan)
        measured[inside] = self.depth_m[v[inside], u[inside]] / self.scale
        ok = np.isfinite(measured) & (measured > 0)
        if ok.sum() < MIN_POINTS:
            return None
        rays = np.stack([(u[ok] - K[0, 2]) / K[0, 0], (v[ok] - K[1, 2]) / K[1, 1], np.ones(int(ok.sum()))], axis=1)
        seen_height = measured[ok] * (rays @ up) + self.table.height_m
        return float(np.median(seen_height - fitted_height[ok])), float(np.median(z[ok]))

    def disagrees(self, mesh: trimesh.Trimesh, cam_T_obj: np.ndarray) -> str:
        """Why the depth says ``cam_T_obj`` is not where the object is ('' if it agrees or cannot tell).

        Only a surface seen higher than the fit's counts: something stands where the object's surface would
        be, as a look-alike does. A surface seen lower is what a real stereo camera shows of a thin or narrow
        part too (its matching window blends the part into the table), so it tells nothing."""
        found = self.disagreement_m(mesh, cam_T_obj)
        if found is None:
            return ""
        gap, range_m = found
        tolerance = self.tolerance_m + self.tolerance_rel * range_m
        if gap <= tolerance:
            return ""
        return (f"the depth sees a surface {1e3 * gap:.0f} mm higher than the fit's "
                f"(tolerance {1e3 * tolerance:.0f} mm)")
