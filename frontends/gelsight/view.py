"""The object seen through the GelSight viewport: an orthographic height map and its normals.

The gel frame is the GelSight camera's optical frame (x right, y down, z toward the object); the gel
surface lies at z = gel_distance_mm. Pixel (u, v) of a ``GelView`` looks along +z from
x = cx_mm + (u − (W−1)/2)·pixmm, y = cy_mm + (v − (H−1)/2)·pixmm.

pyrender has no normal buffer, so each face is drawn in a flat colour that encodes its index. The face
under each pixel centre then gives an exact normal, and an exact depth from the face's plane (free of
depth-buffer quantization). One colour+depth render per call; scenes are cached per mesh.
"""

from __future__ import annotations

import logging
import threading
import weakref
from dataclasses import dataclass

import numpy as np

from vtloc.frontends.core import render
from vtloc.frontends.core.errors import InputError, MeshError
from vtloc.frontends.core.rig import GelSightConfig

log = logging.getLogger(__name__)

ZNEAR_M = 1e-3
ZFAR_M = 0.3
# Faces seen this close to edge-on get their depth from the depth buffer, not from their plane.
GRAZING_NZ = 0.05


@dataclass(frozen=True)
class GelView:
    """An orthographic window in the gel frame: size in pixels, mm per pixel, and its centre in mm."""

    width: int
    height: int
    pixmm: float
    cx_mm: float = 0.0
    cy_mm: float = 0.0

    def __post_init__(self):
        if self.width <= 0 or self.height <= 0:
            raise InputError(f"GelView: size must be positive, got {self.width}x{self.height}")
        if not self.pixmm > 0:
            raise InputError(f"GelView.pixmm: must be positive, got {self.pixmm}")

    @classmethod
    def from_config(cls, gel_cfg: GelSightConfig, level: int = 0) -> GelView:
        """The full sensor view at pyramid level ``level`` (each level halves the resolution).

        Level l's pixel is the mean of a 2^l × 2^l block of level 0, and its centre is that block's centre,
        so ``downsample`` of a level-0 map and a render at level l agree pixel for pixel.
        """
        f = 2 ** int(level)
        if gel_cfg.width % f or gel_cfg.height % f:
            raise InputError(f"level {level}: {gel_cfg.width}x{gel_cfg.height} is not divisible by {f}")
        return cls(gel_cfg.width // f, gel_cfg.height // f, gel_cfg.pixmm * f)

    def crop(self, u0: int, v0: int, width: int, height: int) -> GelView:
        """The sub-window whose top-left pixel is (u0, v0) of this view, at the same resolution."""
        if u0 < 0 or v0 < 0 or u0 + width > self.width or v0 + height > self.height:
            raise InputError(f"crop ({u0}, {v0}, {width}, {height}) leaves the {self.width}x{self.height} view")
        cx = self.cx_mm + (u0 + (width - 1) / 2 - (self.width - 1) / 2) * self.pixmm
        cy = self.cy_mm + (v0 + (height - 1) / 2 - (self.height - 1) / 2) * self.pixmm
        return GelView(width, height, self.pixmm, cx, cy)

    def xy_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """Gel-frame x and y (mm) of every pixel centre, each H×W float64."""
        x = self.cx_mm + (np.arange(self.width) - (self.width - 1) / 2) * self.pixmm
        y = self.cy_mm + (np.arange(self.height) - (self.height - 1) / 2) * self.pixmm
        return np.meshgrid(x, y)


@dataclass
class GelGeometry:
    """What the gel camera would see of a rigid object: nearest-surface depth and normals in the gel frame."""

    z_mm: np.ndarray        # H×W float32, distance along +z to the nearest surface, NaN where none
    normals: np.ndarray     # H×W×3 float32 unit normals pointing back toward the sensor (n_z ≤ 0); NaN where none
    hit: np.ndarray         # H×W bool
    face_id: np.ndarray     # H×W int64, the mesh face under each pixel centre, −1 where none
    view: GelView


def indentation_mm(z_mm: np.ndarray, gel_distance_mm: float) -> np.ndarray:
    """How far the object pushes into the gel at each pixel: max(0, gel_distance_mm − z_mm), 0 where no hit."""
    z = np.asarray(z_mm, dtype=np.float64)
    ind = np.where(np.isfinite(z), gel_distance_mm - z, 0.0)
    return np.maximum(ind, 0.0).astype(np.float32)


def downsample(img: np.ndarray, levels: int = 1) -> np.ndarray:
    """Mean over 2^levels blocks (NaN-aware for float maps), matching ``GelView.from_config(cfg, level)``."""
    out = np.asarray(img, dtype=np.float64)
    f = 2**levels
    if levels > 0 and not np.isnan(out).any() and out.shape[0] % f == 0 and out.shape[1] % f == 0 \
            and (out.ndim == 2 or out.shape[2] <= 4):
        import cv2  # INTER_AREA at an integer factor is the exact block mean, and fast

        return cv2.resize(out, (out.shape[1] // f, out.shape[0] // f), interpolation=cv2.INTER_AREA)
    for _ in range(levels):
        h, w = out.shape[0] // 2, out.shape[1] // 2
        blocks = out[: 2 * h, : 2 * w].reshape(h, 2, w, 2, *out.shape[2:])
        with np.errstate(invalid="ignore"):
            out = np.nanmean(blocks, axis=(1, 3)) if np.isnan(blocks).any() else blocks.mean(axis=(1, 3))
    return out


class GelRenderer:
    """Renders one mesh through gel views at many poses; builds its GPU scene once."""

    def __init__(self, mesh):
        faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))))
        if len(faces) == 0:
            raise MeshError("GelRenderer: the mesh has no faces")
        if len(faces) >= 2**24 - 1:
            raise MeshError(f"GelRenderer: {len(faces)} faces do not fit a 24-bit face id")
        self.mesh = mesh
        self.face_normals_m = np.asarray(mesh.face_normals, dtype=np.float64)
        self.face_point_m = np.asarray(mesh.triangles[:, 0], dtype=np.float64)
        pr = render.pyrender()
        self._scene = pr.Scene(bg_color=[0, 0, 0, 0], ambient_light=[0, 0, 0])
        self._node = self._scene.add(self._face_id_mesh(pr, mesh))
        self._cam_node = None
        self._cam_key = None

    @staticmethod
    def _face_id_mesh(pr, mesh):
        # Every face gets its own three vertices, all in the colour that encodes (face index + 1).
        tri = np.asarray(mesh.triangles, dtype=np.float32).reshape(-1, 3)
        ids = np.repeat(np.arange(1, len(mesh.faces) + 1, dtype=np.int64), 3)
        rgb = np.column_stack([(ids >> 16) & 255, (ids >> 8) & 255, ids & 255]).astype(np.float32) / 255.0
        colors = np.column_stack([rgb, np.ones(len(ids), np.float32)])
        material = pr.MetallicRoughnessMaterial(baseColorFactor=[1.0, 1.0, 1.0, 1.0], doubleSided=True)
        prim = pr.Primitive(positions=tri, color_0=colors, material=material, mode=4)
        return pr.Mesh(primitives=[prim])

    def _set_camera(self, view: GelView) -> None:
        key = (view.width, view.height, view.pixmm, view.cx_mm, view.cy_mm)
        if key == self._cam_key:
            return
        pr = render.pyrender()
        if self._cam_node is not None:
            self._scene.remove_node(self._cam_node)
        cam = pr.OrthographicCamera(xmag=view.width * view.pixmm / 2000.0, ymag=view.height * view.pixmm / 2000.0,
                                    znear=ZNEAR_M, zfar=ZFAR_M)
        gel_T_cam = np.eye(4)
        gel_T_cam[:2, 3] = [view.cx_mm / 1000.0, view.cy_mm / 1000.0]
        self._cam_node = self._scene.add(cam, pose=render.gl_pose(gel_T_cam))
        self._cam_key = key

    def render(self, gel_T_obj: np.ndarray, view: GelView) -> GelGeometry:
        gel_T_obj = np.asarray(gel_T_obj, dtype=np.float64)
        if gel_T_obj.shape != (4, 4) or not np.all(np.isfinite(gel_T_obj)):
            raise InputError(f"gel_T_obj: expected a finite 4x4 pose, got {gel_T_obj!r}")
        pr = render.pyrender()
        with _render_lock:  # the scenes share one EGL context
            renderer = _offscreen(view.width, view.height)
            self._set_camera(view)
            self._scene.set_pose(self._node, gel_T_obj)
            color, depth = renderer.render(self._scene, flags=pr.RenderFlags.FLAT)
        c = color[..., :3].astype(np.int64)
        face_id = ((c[..., 0] << 16) | (c[..., 1] << 8) | c[..., 2]) - 1
        hit = (face_id >= 0) & (depth > 0)
        face_id[~hit] = -1
        return self._geometry(gel_T_obj, view, face_id, hit, depth)

    def _geometry(self, gel_T_obj, view, face_id, hit, depth) -> GelGeometry:
        ids = face_id[hit]
        # Plane coefficients for whichever is fewer: the hit pixels (a small view of a big mesh) or the
        # faces (a big view), then gathered per pixel.
        if ids.size < len(self.face_normals_m):
            n, a, b, c, safe = self._face_planes(gel_T_obj, ids)
        else:
            n, a, b, c, safe = (v[ids] for v in self._face_planes(gel_T_obj, None))
        x, y = view.xy_mm()
        z = a * x[hit] + b * y[hit] + c
        grazing = ~safe
        if grazing.any():
            z[grazing] = _orthographic_depth_mm(depth[hit][grazing])
        z_mm = np.full(hit.shape, np.nan, np.float32)
        z_mm[hit] = z
        normals = np.full((*hit.shape, 3), np.nan, np.float32)
        normals[hit] = n
        return GelGeometry(z_mm, normals, hit, face_id, view)

    def _face_planes(self, gel_T_obj: np.ndarray, faces: np.ndarray | None):
        """Sensor-facing normals and the planes z = a·x + b·y + c (gel frame, mm) of ``faces`` (None: all)."""
        R, t_mm = gel_T_obj[:3, :3], gel_T_obj[:3, 3] * 1000.0
        fn = self.face_normals_m if faces is None else self.face_normals_m[faces]
        fp = self.face_point_m if faces is None else self.face_point_m[faces]
        # einsum, not @: BLAS threads thrash on a shared 2-core machine.
        n_f = np.einsum("fj,ij->fi", fn, R)
        n_f *= -np.sign(n_f[:, 2:3] + 1e-300)  # face the sensor: the gel looks along +z
        p_f = np.einsum("fj,ij->fi", fp, R) * 1000.0 + t_mm
        nz_f = n_f[:, 2]
        safe_f = np.abs(nz_f) > GRAZING_NZ
        nz_safe = np.where(safe_f, nz_f, -1.0)
        a_f, b_f = -n_f[:, 0] / nz_safe, -n_f[:, 1] / nz_safe
        c_f = p_f[:, 2] - a_f * p_f[:, 0] - b_f * p_f[:, 1]
        return n_f, a_f, b_f, c_f, safe_f


def _orthographic_depth_mm(d_m: np.ndarray) -> np.ndarray:
    """Undo pyrender's perspective linearization of the depth buffer for an orthographic camera.

    Same map as ``render.orthographic_depth``; here it is applied to a colour+depth render.
    """
    d = np.asarray(d_m, dtype=np.float64)
    z_ndc = (ZFAR_M + ZNEAR_M - 2.0 * ZNEAR_M * ZFAR_M / d) / (ZFAR_M - ZNEAR_M)
    return (ZNEAR_M + 0.5 * (z_ndc + 1.0) * (ZFAR_M - ZNEAR_M)) * 1000.0


_cache_lock = threading.Lock()
_render_lock = threading.RLock()
_renderer = None


def _offscreen(width: int, height: int):
    """One offscreen renderer for every gel view, resized as needed.

    A pyrender mesh binds to the GL context it was first drawn in, so all gel scenes must share one
    context; ``render.offscreen`` keeps one context per image size, which would not work here.
    """
    global _renderer
    if _renderer is None:
        _renderer = render.pyrender().OffscreenRenderer(viewport_width=width, viewport_height=height)
    elif (_renderer.viewport_width, _renderer.viewport_height) != (width, height):
        _renderer.viewport_width, _renderer.viewport_height = width, height
    return _renderer
_renderers: dict[int, tuple[weakref.ref, GelRenderer]] = {}


def renderer_for(mesh) -> GelRenderer:
    """The cached ``GelRenderer`` of ``mesh`` (one per live mesh object)."""
    with _cache_lock:
        key = id(mesh)
        entry = _renderers.get(key)
        if entry is not None and entry[0]() is mesh:
            return entry[1]
        for k in [k for k, (ref, _) in _renderers.items() if ref() is None]:
            del _renderers[k]
        r = GelRenderer(mesh)
        _renderers[key] = (weakref.ref(mesh), r)
        return r


def faces_near_view(mesh, gel_T_obj: np.ndarray, view: GelView, margin_mm: float = 3.0) -> np.ndarray:
    """Bool per face of ``mesh``: a vertex inside ``view`` (grown by ``margin_mm``) at ``gel_T_obj``."""
    T = np.asarray(gel_T_obj, dtype=np.float64)
    v_mm = (np.asarray(mesh.vertices) @ T[:3, :3].T + T[:3, 3]) * 1000.0
    half_w = view.width * view.pixmm / 2 + margin_mm
    half_h = view.height * view.pixmm / 2 + margin_mm
    inside = ((np.abs(v_mm[:, 0] - view.cx_mm) < half_w) & (np.abs(v_mm[:, 1] - view.cy_mm) < half_h)
              & (v_mm[:, 2] > ZNEAR_M * 1000))
    keep = inside[mesh.faces].any(axis=1)
    if not keep.any():
        raise MeshError(f"crop_to_view: no face of the mesh lies within {margin_mm} mm of the view")
    return keep


def crop_to_view(mesh, gel_T_obj: np.ndarray, view: GelView, margin_mm: float = 3.0, keep: np.ndarray | None = None):
    """The faces of ``mesh`` with a vertex inside ``view`` (grown by ``margin_mm``) at ``gel_T_obj``.

    Rasterizing a whole object to look at a few mm² costs most of a render; an aligner that moves the
    pose by less than the margin can render this smaller mesh instead. ``keep`` is a precomputed
    ``faces_near_view`` mask.
    """
    import trimesh

    if keep is None:
        keep = faces_near_view(mesh, gel_T_obj, view, margin_mm)
    return trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)[keep],
                           face_normals=np.asarray(mesh.face_normals)[keep], process=False)


def renderer_near(mesh, gel_T_obj: np.ndarray, view: GelView, margin_mm: float,
                  max_kept_fraction: float = 0.5) -> GelRenderer:
    """A renderer good for ``view`` at poses within ``margin_mm`` of ``gel_T_obj``.

    The crop pays for itself only when it drops most of the mesh: building and uploading a new scene
    costs about as much as drawing the faces it saves. Otherwise the mesh's cached renderer serves.
    """
    keep = faces_near_view(mesh, gel_T_obj, view, margin_mm)
    if keep.mean() > max_kept_fraction:
        return renderer_for(mesh)
    return GelRenderer(crop_to_view(mesh, gel_T_obj, view, margin_mm, keep=keep))


def render_gel_geometry(mesh, gel_T_obj: np.ndarray, gel_cfg: GelSightConfig, level: int = 0,
                        roi: tuple[int, int, int, int] | None = None) -> GelGeometry:
    """Depth and normals of ``mesh`` at ``gel_T_obj`` (metres) through the GelSight viewport.

    ``level`` renders pyramid level l (resolution halved l times, same field); ``roi = (u0, v0, w, h)``
    renders only that window, in that level's pixels.
    """
    view = GelView.from_config(gel_cfg, level)
    if roi is not None:
        view = view.crop(*roi)
    return renderer_for(mesh).render(gel_T_obj, view)
