"""Loading user meshes (STL, OBJ, PLY, GLB, ...) with checks that fail early and say why.

vtloc works in metres. The most common mistake with a mesh file is its unit: a CAD export in mm read
as metres is 1000× too large, and a mesh converted twice is 1000× too small. Both are caught from the
bounding box before anything renders, and the message names the file and the likely mistake.

Meshes are capped: one with more than ``max_faces`` triangles (``VTLOC_MAX_MESH_FACES``, default 1 M) is
decimated to that many with a warning, since rendering, the edge model and the log's mesh scale with it
(a 5 M-face scan took 7 GB for a short replay); a file that declares more than ``HARD_MAX_FACES`` is
refused before it is read. Vertices are checked before trimesh processes the mesh, which would otherwise
drop the faces of non-finite vertices silently.
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import struct
from pathlib import Path

import numpy as np
import trimesh

from vtloc.frontends.core.errors import MeshError

log = logging.getLogger(__name__)

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".glb", ".gltf", ".off")
MAX_EXTENT_M = 2.0     # larger than any object a UR5e hand localizes on a table
MIN_EXTENT_M = 0.005   # smaller than a GelSight's footprint
DEFAULT_MAX_FACES = 1_000_000
HARD_MAX_FACES = 20_000_000       # declared in a file's header: refused unread (about 1 GB of STL)


def max_faces_default() -> int:
    """The face cap: ``VTLOC_MAX_MESH_FACES`` when set, else 1 M."""
    text = os.environ.get("VTLOC_MAX_MESH_FACES", "")
    try:
        value = int(text) if text else DEFAULT_MAX_FACES
    except ValueError:
        raise MeshError(f"VTLOC_MAX_MESH_FACES={text!r}: expected a whole number of faces") from None
    if value < 12:
        raise MeshError(f"VTLOC_MAX_MESH_FACES={text!r}: needs at least 12 faces")
    return value


def declared_faces(path: Path) -> int | None:
    """The face count a binary STL or a PLY states in its header (read without loading the mesh)."""
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
            size = os.fstat(f.fileno()).st_size
    except OSError:
        return None
    suffix = path.suffix.lower()
    if suffix == ".stl" and len(head) >= 84 and not head[:5].lower() == b"solid":
        (n,) = struct.unpack("<I", head[80:84])
        return n if 84 + 50 * n == size else None
    if suffix == ".ply":
        m = re.search(rb"element\s+face\s+(\d+)", head)
        return int(m.group(1)) if m else None
    return None


def decimate(mesh: trimesh.Trimesh, max_faces: int) -> trimesh.Trimesh:
    """At most ``max_faces`` faces by vertex clustering: vertices on a grid merge into their mean, and the
    faces they collapse are dropped. The cell starts where the area allows ``max_faces`` / 3 cells and grows
    until the count fits; the shape keeps its extents to within one cell. Grid cells and faces are keyed as
    single integers, so millions of faces take seconds."""
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    lo = vertices.min(axis=0)
    span = float(np.max(vertices.max(axis=0) - lo))
    area = float(np.sum(np.linalg.norm(np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]],
                                                vertices[faces[:, 2]] - vertices[faces[:, 0]]), axis=1))) / 2
    cell = max(np.sqrt(max(area, 1e-12) / (max_faces / 3)), span / (1 << 20), 1e-9)
    for _ in range(40):
        grid = np.floor((vertices - lo) / cell).astype(np.int64)          # < 2^21 per axis: one int64 key
        _, cluster, counts = np.unique((grid[:, 0] << 42) | (grid[:, 1] << 21) | grid[:, 2],
                                       return_inverse=True, return_counts=True)
        cluster = cluster.ravel()
        merged = np.column_stack([np.bincount(cluster, weights=vertices[:, i], minlength=counts.size)
                                  for i in range(3)]) / counts[:, None]
        f = cluster[faces]
        f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
        if counts.size < (1 << 21):                                       # the same face, whatever its order
            s = np.sort(f, axis=1)
            _, first = np.unique((s[:, 0] << 42) | (s[:, 1] << 21) | s[:, 2], return_index=True)
            f = f[np.sort(first)]
        if len(f) <= max_faces:
            return trimesh.Trimesh(merged, f, process=True)
        cell *= 1.25
    raise MeshError(f"could not decimate the mesh to {max_faces} faces")


def file_sha256(path: str | Path) -> str:
    """The hex sha256 of a file, for log metadata (which mesh a result belongs to)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def check_extents(mesh: trimesh.Trimesh, where: str) -> None:
    """Raise MeshError when the bounding box is implausible for an object in metres."""
    extent = float(np.max(mesh.extents))
    if extent > MAX_EXTENT_M:
        raise MeshError(
            f"{where}: largest bounding-box extent is {extent:.4g} m, over {MAX_EXTENT_M:g} m: the mesh is "
            f"probably in millimetres; vtloc expects metres (load it with scale=0.001)")
    if extent < MIN_EXTENT_M:
        raise MeshError(
            f"{where}: largest bounding-box extent is {extent:.4g} m, under {MIN_EXTENT_M * 1000:g} mm: the mesh "
            f"was probably scaled to metres twice (or is in km); vtloc expects metres (rescale it by 1000)")


def load_mesh(path: str | Path, scale: float = 1.0, max_faces: int | None = None) -> trimesh.Trimesh:
    """Load one triangle mesh in metres from ``path``, times ``scale`` (e.g. 0.001 for a mesh in mm).

    Scenes (GLB, multi-object OBJ) are flattened into one mesh in their scene frame. Raises MeshError,
    naming the file, for a missing, unreadable or empty file, a scene with no triangles, non-finite
    vertices, a bounding box over 2 m or under 5 mm, or a header that declares over ``HARD_MAX_FACES``
    faces. Over ``max_faces`` (default ``max_faces_default()``) the mesh is decimated, with a warning.
    """
    p = Path(path)
    if not p.is_file():
        raise MeshError(f"{p}: mesh file does not exist")
    if p.suffix.lower() not in MESH_SUFFIXES:
        raise MeshError(f"{p}: unsupported mesh format {p.suffix!r} (supported: {', '.join(MESH_SUFFIXES)})")
    if p.stat().st_size == 0:
        raise MeshError(f"{p}: mesh file is empty")
    if not (scale > 0 and np.isfinite(scale)):
        raise MeshError(f"{p}: scale must be positive and finite, got {scale}")
    cap = max_faces_default() if max_faces is None else int(max_faces)
    declared = declared_faces(p)
    if declared is not None and declared > HARD_MAX_FACES:
        raise MeshError(f"{p}: the file declares {declared:,} faces, over the {HARD_MAX_FACES:,} that vtloc reads; "
                        f"decimate it first")
    try:
        loaded = trimesh.load(p, process=False)
    except Exception as exc:  # trimesh raises many types for corrupt files; all mean the same here
        raise MeshError(f"{p}: cannot read mesh: {type(exc).__name__}: {exc}") from exc

    if isinstance(loaded, trimesh.Scene):
        if not loaded.geometry:
            raise MeshError(f"{p}: the file holds a scene with no geometry")
        try:
            loaded = loaded.to_mesh()
        except Exception as exc:
            raise MeshError(f"{p}: cannot flatten the scene into one mesh: {exc}") from exc
    if not isinstance(loaded, trimesh.Trimesh):
        raise MeshError(f"{p}: not a triangle mesh (got {type(loaded).__name__})")
    if len(loaded.faces) == 0 or len(loaded.vertices) == 0:
        raise MeshError(f"{p}: mesh has no triangles")
    bad = ~np.all(np.isfinite(loaded.vertices), axis=1)
    if bad.any():
        raise MeshError(f"{p}: {int(bad.sum())} of {len(bad)} vertices have non-finite coordinates (NaN or "
                        f"infinity)")
    n = len(loaded.faces)
    if n > cap:     # decimated before trimesh's processing, which costs seconds and gigabytes on millions
        mesh = decimate(loaded, cap)
        log.warning("%s: %s faces, over the cap of %s (VTLOC_MAX_MESH_FACES): decimated to %s", p, f"{n:,}",
                    f"{cap:,}", f"{len(mesh.faces):,}")
    else:
        mesh = trimesh.Trimesh(loaded.vertices, loaded.faces, process=True)
    if len(mesh.faces) == 0:
        raise MeshError(f"{p}: mesh has no triangles that are not degenerate")
    if scale != 1.0:
        mesh = mesh.copy()
        mesh.apply_scale(scale)
    check_extents(mesh, str(p))
    if not mesh.is_watertight:
        log.info("%s: mesh is not watertight; depth renders are fine, volume-based checks are not", p)
    return mesh
