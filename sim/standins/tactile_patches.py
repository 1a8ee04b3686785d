"""Procedural contact patches for tactile alignment tests and the tactile bench.

Each patch is a height-field sheet in the obj frame (metres, z up) with relief in mm-scale features:
- ``textured``: random smooth bumps (observes all six directions);
- ``ridge``: one straight rounded ridge along obj y (the along-ridge shift is unobservable);
- ``flat``: a plane (only distance and two tilts are observable);
- ``teeth``: a row of rounded teeth along obj x with a fixed period, on a raised band (repetitive).
``touch`` presses a patch into the gel and returns maps shaped like the reconstruction's (a fast, idealized
stand-in); ``gelsight_touch`` renders the press through the GelSight simulator and reconstructs it with a
calibration, the whole chain a real touch goes through.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.ndimage import gaussian_filter

from vtloc.frontends.core.poses import make_pose
from vtloc.frontends.core.rig import GelSightConfig
from vtloc.frontends.gelsight.view import indentation_mm, render_gel_geometry

PATCH_KINDS = ("textured", "ridge", "flat", "teeth")
TEETH_PERIOD_MM = 1.2
# obj +z (the patch's outward normal) faces the sensor: a half turn about x.
GEL_R_OBJ_FACING = np.diag([1.0, -1.0, -1.0])


def height_field_mesh(height_mm: np.ndarray, step_mm: float) -> trimesh.Trimesh:
    """A triangulated sheet z = height over a centred grid; vertices in metres."""
    h, w = height_mm.shape
    x = (np.arange(w) - (w - 1) / 2) * step_mm
    y = (np.arange(h) - (h - 1) / 2) * step_mm
    X, Y = np.meshgrid(x, y)
    verts = np.column_stack([X.ravel(), Y.ravel(), height_mm.ravel()]) / 1000.0
    idx = np.arange(h * w).reshape(h, w)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    faces = np.concatenate([np.column_stack([a, c, b]), np.column_stack([b, c, d])])
    return trimesh.Trimesh(verts, faces, process=False)


def patch_height_mm(kind: str, size_mm: float = 30.0, step_mm: float = 0.15, seed: int = 0) -> np.ndarray:
    """The relief of one patch kind on an n×n grid (mm)."""
    n = round(size_mm / step_mm) + 1
    c = (np.arange(n) - (n - 1) / 2) * step_mm
    X, Y = np.meshgrid(c, c)
    if kind == "flat":
        return np.zeros((n, n))
    if kind == "ridge":
        return 0.4 * np.exp(-0.5 * (X / 0.8) ** 2)
    if kind == "teeth":
        phase = np.cos(2 * np.pi * X / TEETH_PERIOD_MM)
        band = 0.5 * (np.tanh((3.0 - np.abs(Y)) / 0.3) + 1.0)   # a 6 mm wide row, so y is observed
        return band * (0.2 + 0.15 * phase)
    if kind == "textured":
        rng = np.random.default_rng(seed)
        noise = gaussian_filter(rng.standard_normal((n, n)), sigma=0.6 / step_mm)
        return 0.25 * noise / noise.std()
    raise ValueError(f"kind: {kind!r} is not one of {PATCH_KINDS}")


def make_patch(kind: str, seed: int = 0) -> trimesh.Trimesh:
    return height_field_mesh(patch_height_mm(kind, seed=seed), 0.15)


def touching_pose(mesh: trimesh.Trimesh, gel_cfg: GelSightConfig, press_mm: float = 0.8,
                  rotvec_deg=(0.0, 0.0, 0.0), offset_mm=(0.0, 0.0)) -> np.ndarray:
    """``gel_T_obj`` with the patch facing the sensor, turned by ``rotvec_deg`` and shifted in-plane by
    ``offset_mm``, pressed ``press_mm`` into the gel at its highest point in view."""
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix() @ GEL_R_OBJ_FACING
    T = make_pose(R, [offset_mm[0] / 1000.0, offset_mm[1] / 1000.0, 0.03])
    z = render_gel_geometry(mesh, T, gel_cfg, level=2).z_mm
    T[2, 3] -= (float(np.nanmin(z)) - (gel_cfg.gel_distance_mm - press_mm)) / 1000.0
    return T


@dataclass
class Touch:
    """Measured maps of one simulated touch, shaped like the reconstruction's output."""

    depth_mm: np.ndarray     # H×W indentation
    normals: np.ndarray      # H×W×3, n_z < 0
    mask: np.ndarray         # H×W bool contact


def touch(mesh: trimesh.Trimesh, gel_T_obj: np.ndarray, gel_cfg: GelSightConfig, *, depth_noise_mm: float = 0.005,
          normal_noise: float = 0.02, blur_px: float = 2.0, min_depth_mm: float = 0.03,
          rng: np.random.Generator | None = None) -> Touch:
    """Press the mesh at ``gel_T_obj`` and return indentation, normals and contact mask with noise.

    The gel low-passes the indentation (``blur_px``); normals come from the blurred height, as a
    reconstruction would give them.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    geo = render_gel_geometry(mesh, gel_T_obj, gel_cfg)
    ind = gaussian_filter(indentation_mm(geo.z_mm, gel_cfg.gel_distance_mm).astype(np.float64), blur_px)
    mask = ind > min_depth_mm
    depth = ind + depth_noise_mm * gaussian_filter(rng.standard_normal(ind.shape), 1.0) * 2.0
    normals = normals_from_depth(ind, gel_cfg.pixmm)
    normals += normal_noise * rng.standard_normal(normals.shape)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    return Touch(depth.astype(np.float32), normals.astype(np.float32), mask)


def normals_from_depth(depth_mm: np.ndarray, pixmm: float) -> np.ndarray:
    """Sensor-facing unit normals of the surface z = gel_distance − depth."""
    gy, gx = np.gradient(np.asarray(depth_mm, dtype=np.float64), pixmm)
    n = np.stack([-gx, -gy, -np.ones_like(gx)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def gelsight_touch(mesh: trimesh.Trimesh, gel_T_obj: np.ndarray, simulator, calib, stamp_ns: int = 1) -> Touch:
    """Press the mesh at ``gel_T_obj`` through ``simulator`` (a ``GelSightSimulator``), then reconstruct
    the raw frame against the simulator's background with ``calib``: the maps a real touch would give.

    An invalid reconstruction comes back with an empty mask (the aligner then reports no contact)."""
    from vtloc.frontends.gelsight.reconstruct import reconstruct

    frame, _ = simulator.render(mesh, gel_T_obj, stamp_ns)
    background = simulator.background(stamp_ns + 1)
    rec = reconstruct(frame.image, background.image, calib, simulator.cfg.pixmm)
    return Touch(rec.depth_mm, rec.normals, rec.mask if rec.valid else np.zeros_like(rec.mask))
