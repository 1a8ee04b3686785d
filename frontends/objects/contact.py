"""The default contact point of a mesh: a patch the gel can reach from above, textured where possible.

The hand comes down vertically, so the gel can only press a patch that is the topmost surface where it
lies, faces up, and is flat enough that the gel's centre reaches it before the rim of the gel lands on
a higher neighbour. Among such patches the one with the most relief wins (a touch on relief constrains
all six degrees of freedom, a flat one only three), then the one nearest the object's centre (the
servo's and the cameras' best-known place) and highest. The old rule, a vertical ray through the bounding box's
centre, lands between a Duplo brick's studs or in a mug's hollow.

The top-down height map comes from vertical rays on a grid (barycentric tests over all faces in chunks:
no ray-tracing library is installed). A mesh with no face reachable from above is refused, naming the
object; so is one larger than the workspace (``check_workspace``).
"""

from __future__ import annotations

import logging

import numpy as np
import trimesh

from vtloc.frontends.core.errors import MeshError

log = logging.getLogger(__name__)

GRID_STEPS = 48                 # height-map samples along the bbox's longer side
PATCH_RADIUS_M = 5e-3           # the patch the gel must be able to press (the sim's relief patch)
MIN_PATCH_RADIUS_M = 2.5e-3     # tried when no full-size patch fits (a thin rim, a stud)
MAX_TILT_DEG = 35.0             # the patch's mean normal within this of vertical
REACH_M = 1.0e-3                # the gel's press depth: neighbours higher than the point by more block it
HOUSING_RADIUS_M = 12e-3        # the sensor's housing around the gel ...
HOUSING_CLEARANCE_M = 3e-3      # ... must clear the surface within it (no pressing into a mug's hollow)
MAX_OBJECT_EXTENT_M = 2.0       # no object of a hand-mounted GelSight is larger


def height_map(mesh: trimesh.Trimesh, steps: int = GRID_STEPS):
    """(xy grid points G×2, top height G (nan where no face), top face's unit normal G×3, step in m)."""
    lo, hi = mesh.bounds
    step = float(max(hi[0] - lo[0], hi[1] - lo[1])) / steps
    centre = (lo + hi) / 2          # the grid holds the centre, so a plain top is touched there
    half = np.floor((hi - lo) / (2 * step))
    xs = centre[0] + step * np.arange(-half[0], half[0] + 1)
    ys = centre[1] + step * np.arange(-half[1], half[1] + 1)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    tri = mesh.triangles
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    v0, v1 = (b - a)[:, :2], (c - a)[:, :2]
    det = v0[:, 0] * v1[:, 1] - v0[:, 1] * v1[:, 0]
    ok = np.abs(det) > 1e-16
    a, b, c, v0, v1, det = a[ok], b[ok], c[ok], v0[ok], v1[ok], det[ok]
    normals = mesh.face_normals[ok]
    top = np.full(len(grid), np.nan)
    top_normal = np.zeros((len(grid), 3))
    fmin, fmax = np.minimum(np.minimum(a, b), c)[:, :2], np.maximum(np.maximum(a, b), c)[:, :2]
    for start in range(0, len(grid), 256):
        g = grid[start:start + 256]
        near = np.all((g[:, None] >= fmin[None] - 1e-9) & (g[:, None] <= fmax[None] + 1e-9), axis=2)
        gi, fi = np.nonzero(near)
        d = g[gi] - a[fi, :2]
        u = (d[:, 0] * v1[fi, 1] - d[:, 1] * v1[fi, 0]) / det[fi]
        v = (v0[fi, 0] * d[:, 1] - v0[fi, 1] * d[:, 0]) / det[fi]
        inside = (u >= -1e-9) & (v >= -1e-9) & (u + v <= 1 + 1e-9)
        gi, fi, u, v = gi[inside], fi[inside], u[inside], v[inside]
        if gi.size == 0:
            continue
        z = a[fi, 2] + u * (b[fi, 2] - a[fi, 2]) + v * (c[fi, 2] - a[fi, 2])
        order = np.lexsort((-z, gi))                 # per grid point, the highest hit first
        gi, fi, z = gi[order], fi[order], z[order]
        first = np.r_[True, gi[1:] != gi[:-1]]
        top[start + gi[first]] = z[first]
        top_normal[start + gi[first]] = normals[fi[first]]
    return grid, top, top_normal, step


def _patch_scores(grid, top, normal, radius_m: float):
    """Per grid point: whether the gel can press the patch of ``radius_m`` there, its relief (m) and the
    patch's mean normal."""
    has = np.isfinite(top)
    feasible = np.zeros(len(grid), bool)
    relief = np.zeros(len(grid))
    mean_normal = np.tile([0.0, 0.0, 1.0], (len(grid), 1))
    cos_tilt = np.cos(np.radians(MAX_TILT_DEG))
    for k in np.flatnonzero(has & (normal[:, 2] > cos_tilt)):
        near = np.linalg.norm(grid - grid[k], axis=1) <= radius_m
        if not np.all(has[near]) or np.count_nonzero(near) < 5:
            continue                                  # off the object's edge, or a hole
        n = normal[near].mean(axis=0)
        n /= np.linalg.norm(n)
        if n[2] < cos_tilt:
            continue
        # heights relative to the patch's tangent plane through the point, out to where the sim's relief
        # patch fades (3 mm beyond it): a higher neighbour there takes the gel first
        rim = np.linalg.norm(grid - grid[k], axis=1) <= radius_m + 3e-3
        rel = grid[rim] - grid[k]
        h_rim = top[rim] - top[k] + (rel @ n[:2]) / n[2]
        if np.nanmax(h_rim) > REACH_M:
            continue
        rel = grid[near] - grid[k]
        h = top[near] - top[k] + (rel @ n[:2]) / n[2]
        housing = np.linalg.norm(grid - grid[k], axis=1) <= HOUSING_RADIUS_M
        if np.nanmax(top[housing]) > top[k] + HOUSING_CLEARANCE_M:
            continue                                  # the housing would hit a wall around the point
        feasible[k] = True
        relief[k] = float(np.std(h))
        mean_normal[k] = n
    return feasible, relief, mean_normal


def choose_contact(mesh: trimesh.Trimesh, object_name: str) -> tuple[np.ndarray, np.ndarray]:
    """The default (point, outward unit normal) in the mesh's frame (see the module doc)."""
    grid, top, normal, _ = height_map(mesh)
    if not np.any(np.isfinite(top) & (normal[:, 2] > 0.0)):
        raise MeshError(f"object {object_name!r}: no face of its mesh can be reached from above (every "
                        f"face seen from above faces down): give a contact point in an object config, or "
                        f"rest the mesh the other way up")
    centre = mesh.bounds.mean(axis=0)[:2]
    size = float(np.linalg.norm(mesh.extents[:2]))
    for radius in (PATCH_RADIUS_M, MIN_PATCH_RADIUS_M):
        feasible, relief, mean_normal = _patch_scores(grid, top, normal, radius)
        if not feasible.any():
            continue
        # relief up to 0.3 mm counts (more is no better for the aligner), then nearness to the centre and
        # height (the top is what the cameras see best, not the floor of a bowl)
        height = (np.nan_to_num(top, nan=0.0) - mesh.bounds[0, 2]) / max(float(mesh.extents[2]), 1e-9)
        score = (np.minimum(relief, 0.3e-3) / 0.3e-3 - np.linalg.norm(grid - centre, axis=1) / size
                 + 0.5 * height)
        k = int(np.argmax(np.where(feasible, score, -np.inf)))
        point = np.array([grid[k, 0], grid[k, 1], top[k]])
        log.debug("contact for %s: %s, normal %s, relief %.3f mm, patch radius %.1f mm", object_name,
                  np.round(point, 4), np.round(mean_normal[k], 3), 1e3 * relief[k], 1e3 * radius)
        return point, mean_normal[k]
    # nothing flat enough anywhere (a ball, a knife's edge): the highest point facing up
    up = np.isfinite(top) & (normal[:, 2] > 0.0)
    k = int(np.flatnonzero(up)[np.argmax(top[up])])
    log.warning("object %r: no patch of %.1f mm radius that the gel can press from above; touching its "
                "highest upward-facing point", object_name, 1e3 * MIN_PATCH_RADIUS_M)
    return np.array([grid[k, 0], grid[k, 1], top[k]]), normal[k] / np.linalg.norm(normal[k])


def check_workspace(mesh: trimesh.Trimesh, object_name: str, workspace_m=None) -> None:
    """Refuse a mesh larger than a hand-mounted GelSight localizes (``MAX_OBJECT_EXTENT_M``) or than the
    workspace box (its extents ``workspace_m``, when given): such a mesh is in the wrong units or not an
    object for this cell."""
    extents = np.asarray(mesh.extents, dtype=np.float64)
    limit = np.full(3, MAX_OBJECT_EXTENT_M) if workspace_m is None else np.minimum(
        MAX_OBJECT_EXTENT_M, np.asarray(workspace_m, dtype=np.float64))
    if np.any(extents > limit):
        axis = "xyz"[int(np.argmax(extents - limit))]
        raise MeshError(f"object {object_name!r}: its mesh is {np.round(extents, 3).tolist()} m, larger than "
                        f"the {'workspace' if workspace_m is not None else 'largest object'} "
                        f"{np.round(limit, 3).tolist()} m along {axis}: wrong units, or not an object for this cell")
