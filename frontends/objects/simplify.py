"""A scan simplified for the edge model, where that moves its surface by less than scan noise.

A YCB scan is 16k triangles of noisy soup: nearly every one of its ~24k triangle edges bends by more
than a degree, so the edge model samples them all as silhouette candidates and then thins them evenly
to its budget, leaving a view's true outline sparsely sampled among samples on flat, noisy faces
(whose normals flip at grazing views). Quadric decimation merges the soup into fewer, larger faces
that follow the shape; the outline then holds most of the budget. Decimation stops where the surface
would move by more than ``tolerance``: the 99th percentile distance of the original vertices to the
simplified surface, checked here (so a small part is decimated less than a large box).

Decimation needs the ``fast-simplification`` package (trimesh's quadric decimation); without it the
full mesh is used and that is logged once.
"""

from __future__ import annotations

import logging

import numpy as np
import trimesh

log = logging.getLogger(__name__)

EDGE_FACES = (2000, 4000, 8000)   # face counts tried, fewest first
TOLERANCE_M = 0.3e-3              # scan noise
TOLERANCE_FRACTION = 0.004        # ... or this share of the largest extent, whichever is larger
_warned: list[bool] = []


def surface_deviation_m(original: trimesh.Trimesh, simplified: trimesh.Trimesh, n: int = 20000) -> float:
    """99th percentile distance of ``original``'s vertices to ``simplified``'s surface (point to plane
    against dense samples of it)."""
    from scipy.spatial import cKDTree

    pts, faces = trimesh.sample.sample_surface(simplified, n, seed=0)
    normals = simplified.face_normals[faces]
    _, j = cKDTree(pts).query(original.vertices)
    along = np.abs(np.einsum("ij,ij->i", original.vertices - pts[j], normals[j]))
    return float(np.percentile(along, 99))


def simplified_for_edges(mesh: trimesh.Trimesh, faces=EDGE_FACES) -> trimesh.Trimesh | None:
    """The fewest-faced decimation of ``mesh`` within tolerance, or None when ``mesh`` is already small
    or none is within it (the edge model then samples ``mesh`` itself)."""
    tolerance = max(TOLERANCE_M, TOLERANCE_FRACTION * float(np.max(mesh.extents)))
    for count in faces:
        if count >= len(mesh.faces):
            return None
        try:
            simple = mesh.simplify_quadric_decimation(face_count=count)
        except (ImportError, ModuleNotFoundError, ValueError) as exc:
            if not _warned:
                _warned.append(True)
                log.info("meshes are not simplified for the edge model: %s", exc)
            return None
        if len(simple.faces) == 0:
            continue
        deviation = surface_deviation_m(mesh, simple)
        if deviation <= tolerance:
            log.debug("edge mesh: %d -> %d faces, deviation %.3f mm", len(mesh.faces), len(simple.faces),
                      1e3 * deviation)
            return simple
    return None
