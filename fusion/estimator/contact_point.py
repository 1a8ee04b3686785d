"""Where the GelSight's approach axis meets the object mesh at an estimate.

The approach axis is the gel camera's optical axis (z of the ``gel`` frame). The ray is cast in the
object frame: a bounding-sphere test over every triangle keeps the few the ray can meet, and an exact
Möller–Trumbore test picks the nearest (no rtree or embree needed). The estimator predicts the contact
after every update, so the per-mesh arrays are built once.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from vtloc.frontends.core.poses import inverse

if TYPE_CHECKING:
    import trimesh


class _RayTriangles:
    """A mesh's triangles prepared once for ray casts: edge vectors (Möller–Trumbore) and bounding spheres."""

    def __init__(self, mesh: trimesh.Trimesh):
        tris = np.asarray(mesh.triangles, dtype=np.float64)
        self.v0 = tris[:, 0]
        self.e1 = tris[:, 1] - self.v0
        self.e2 = tris[:, 2] - self.v0
        self.center = tris.mean(axis=1)
        self.radius = np.linalg.norm(tris - self.center[:, None, :], axis=2).max(axis=1)

    def first_hit(self, origin: np.ndarray, direction: np.ndarray) -> np.ndarray | None:
        d = direction / np.linalg.norm(direction)
        # Keep the triangles whose bounding sphere the ray's line passes through: a few out of many.
        rel = self.center - origin
        along = rel @ d
        perp2 = np.einsum("ij,ij->i", rel, rel) - along**2
        idx = np.flatnonzero((perp2 <= self.radius**2 + 1e-18) & (along >= -self.radius))
        if idx.size == 0:
            return None
        e1, e2, v0 = self.e1[idx], self.e2[idx], self.v0[idx]
        p = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, p)
        ok = np.abs(det) > 1e-18
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = origin - v0
        u = np.einsum("ij,ij->i", s, p) * inv
        q = np.cross(s, e1)
        v = (q @ d) * inv
        t = np.einsum("ij,ij->i", e2, q) * inv
        tol = 1e-9
        hit = ok & (u >= -tol) & (v >= -tol) & (u + v <= 1 + tol) & (t > -1e-9)
        if not hit.any():
            return None
        return origin + float(t[hit].min()) * d


_PREPARED: dict[int, tuple[object, _RayTriangles]] = {}


def _prepared(mesh: trimesh.Trimesh) -> _RayTriangles:
    """The mesh's prepared triangles, built on its first cast (meshes are not modified after loading)."""
    key = id(mesh)
    hit = _PREPARED.get(key)
    if hit is None or hit[0] is not mesh:
        if len(_PREPARED) > 16:
            _PREPARED.clear()
        hit = (mesh, _RayTriangles(mesh))
        _PREPARED[key] = hit
    return hit[1]


def first_hit(mesh: trimesh.Trimesh, origin: np.ndarray, direction: np.ndarray) -> np.ndarray | None:
    """The nearest point where the ray (origin, direction) meets the mesh, or None."""
    return _prepared(mesh).first_hit(np.asarray(origin, dtype=np.float64), np.asarray(direction, dtype=np.float64))


def predicted_contact_obj(mesh: trimesh.Trimesh, world_T_obj: np.ndarray, world_T_gel: np.ndarray) -> np.ndarray | None:
    """Point (obj frame, m) where the gel's optical axis first meets the mesh, or None if it misses."""
    obj_T_gel = inverse(world_T_obj) @ np.asarray(world_T_gel, dtype=np.float64)
    origin = obj_T_gel[:3, 3]
    direction = obj_T_gel[:3, 2] / np.linalg.norm(obj_T_gel[:3, 2])
    return first_hit(mesh, origin, direction)
