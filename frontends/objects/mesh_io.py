"""Loading user meshes (STL, OBJ, PLY, GLB, ...) with checks that fail early and say why.

vtloc works in metres. The most common mistake with a mesh file is its unit: a CAD export in mm read
as metres is 1000× too large, and a mesh converted twice is 1000× too small. Both are caught from the
bounding box before anything renders, and the message names the file and the likely mistake.
"""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path

import numpy as np
import trimesh

from vtloc.frontends.core.errors import MeshError

log = logging.getLogger(__name__)

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".glb", ".gltf", ".off")
MAX_EXTENT_M = 2.0     # larger than any object a UR5e hand localizes on a table
MIN_EXTENT_M = 0.005   # smaller than a GelSight's footprint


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


def load_mesh(path: str | Path, scale: float = 1.0) -> trimesh.Trimesh:
    """Load one triangle mesh in metres from ``path``, times ``scale`` (e.g. 0.001 for a mesh in mm).

    Scenes (GLB, multi-object OBJ) are flattened into one mesh in their scene frame. Raises MeshError,
    naming the file, for a missing, unreadable or empty file, a scene with no triangles, non-finite
    vertices, or a bounding box over 2 m or under 5 mm.
    """
    p = Path(path)
    if not p.is_file():
        raise MeshError(f"{p}: mesh file does not exist")
    if p.suffix.lower() not in MESH_SUFFIXES:
        raise MeshError(f"{p}: unsupported mesh format {p.suffix!r} (supported: {', '.join(MESH_SUFFIXES)})")
    if p.stat().st_size == 0:
        raise MeshError(f"{p}: mesh file is empty")
    if not scale > 0:
        raise MeshError(f"{p}: scale must be positive, got {scale}")
    try:
        loaded = trimesh.load(p, process=True)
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
    if not np.all(np.isfinite(loaded.vertices)):
        raise MeshError(f"{p}: mesh has non-finite vertex coordinates")

    mesh = loaded
    if scale != 1.0:
        mesh = mesh.copy()
        mesh.apply_scale(scale)
    check_extents(mesh, str(p))
    if not mesh.is_watertight:
        log.info("%s: mesh is not watertight; depth renders are fine, volume-based checks are not", p)
    return mesh
