"""Where the GelSight's approach axis meets the object mesh at an estimate (DESIGN §6.4).

The approach axis is the gel camera's optical axis (z of the ``gel`` frame). The ray is cast in the
object frame against every triangle with trimesh's plane-line and barycentric routines (no rtree or
embree needed; one ray against a 16k-face scan is well under a millisecond of numpy).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from vtloc.frontends.poses import inverse

if TYPE_CHECKING:
    import trimesh


def first_hit(mesh: trimesh.Trimesh, origin: np.ndarray, direction: np.ndarray) -> np.ndarray | None:
    """The nearest point where the ray (origin, direction) meets the mesh, or None."""
    from trimesh import intersections  # lazily: trimesh takes a second to import
    from trimesh import triangles as triangles_mod

    tris = np.asarray(mesh.triangles, dtype=np.float64)
    normals = np.asarray(mesh.face_normals, dtype=np.float64)
    n = len(tris)
    location, valid = intersections.planes_lines(
        plane_origins=tris[:, 0, :],
        plane_normals=normals,
        line_origins=np.repeat(origin[None, :], n, axis=0),
        line_directions=np.repeat(direction[None, :], n, axis=0),
    )
    if not np.any(valid):
        return None
    bary = triangles_mod.points_to_barycentric(tris[valid], location)
    inside = np.all((bary > -1e-9) & (bary < 1 + 1e-9), axis=1)
    hits = location[inside]
    distance = (hits - origin) @ direction
    hits, distance = hits[distance > -1e-9], distance[distance > -1e-9]
    if len(hits) == 0:
        return None
    return hits[int(np.argmin(distance))]


def predicted_contact_obj(mesh: trimesh.Trimesh, world_T_obj: np.ndarray, world_T_gel: np.ndarray) -> np.ndarray | None:
    """Point (obj frame, m) where the gel's optical axis first meets the mesh, or None if it misses."""
    obj_T_gel = inverse(world_T_obj) @ np.asarray(world_T_gel, dtype=np.float64)
    origin = obj_T_gel[:3, 3]
    direction = obj_T_gel[:3, 2] / np.linalg.norm(obj_T_gel[:3, 2])
    return first_hit(mesh, origin, direction)
