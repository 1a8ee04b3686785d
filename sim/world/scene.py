"""The synthetic world's pyrender scene: a matte white object on a dark textured table, under fixed
lights (the paper painted its objects matte white on a black background).

The table carries a seeded multi-scale blob texture so that optical flow has something to track at
every distance of the approach.

Lighting is baked: the object is static, the lights are directional and the paint is Lambertian, so each
face's shade does not depend on the viewpoint. It is computed once per face and drawn with pyrender's
FLAT shader, which is 4–10× faster on Mesa's CPU rasterizer than its per-pixel PBR shader with lights.

Every camera gets its own scene copy and its own offscreen renderer: pyrender binds GPU buffers to one
GL context, so one scene must not be drawn by two renderers. Renderers are pooled per camera slot and
reused by later worlds, never deleted: pyrender's EGL ``delete()`` terminates the display that every
other renderer in the process shares.
"""

from __future__ import annotations

import functools
import logging
import threading
from dataclasses import dataclass

import numpy as np
import trimesh

from vtloc.frontends.core import render
from vtloc.sim.world.scenario import TableConfig

log = logging.getLogger(__name__)

_pool_lock = threading.Lock()
_renderer_pool: dict[tuple[str, int, int], object] = {}


def pooled_renderer(slot: str, width: int, height: int):
    """The process's offscreen renderer for one camera slot and image size (created on first use)."""
    key = (slot, int(width), int(height))
    with _pool_lock:
        if key not in _renderer_pool:
            _renderer_pool[key] = render.pyrender().OffscreenRenderer(viewport_width=key[1], viewport_height=key[2])
        return _renderer_pool[key]

OBJECT_RGB = np.array([0.93, 0.93, 0.91])   # matte white paint (display values)
# Every visible face is at least AMBIENT bright, far above the table, so silhouettes stay crisp and
# unbiased in the wide camera's resampled image; the lights add shading that tells faces apart.
AMBIENT = 0.7
# Directional lights: (direction the light travels, in world; weight). Mostly from above, a little from
# the sides so that the object's walls differ in shade.
LIGHTS = (((0.0, 0.0, -1.0), 0.20), ((0.5, 0.3, -0.8), 0.10), ((-0.4, -0.5, -0.8), 0.08))


@functools.lru_cache(maxsize=4)
def table_texture(seed: int, size_px: int) -> np.ndarray:
    """A dark, seeded multi-scale blob texture (RGB uint8, about 5–70 DN) for optical flow to track.

    It is periodic (filtered in the Fourier domain), so the table can tile it without seams.
    """
    rng = np.random.default_rng(seed)
    spectrum = np.fft.rfft2(rng.standard_normal((size_px, size_px)))
    fy = np.fft.fftfreq(size_px)[:, None]
    fx = np.fft.rfftfreq(size_px)[None, :]
    f2 = fx * fx + fy * fy
    acc = np.zeros((size_px, size_px))
    weight_sum = 0.0
    # Octaves from coarse blobs to fine grain: Gaussian low-passes with these feature sizes (texels).
    for feature_px, weight in ((size_px / 16, 0.5), (size_px / 64, 0.8), (size_px / 256, 1.0),
                               (size_px / 1024, 0.8), (1.0, 0.4)):
        sigma = max(feature_px / 2.0, 0.5)
        layer = np.fft.irfft2(spectrum * np.exp(-2.0 * (np.pi * sigma) ** 2 * f2), s=(size_px, size_px))
        acc += weight * layer / max(float(layer.std()), 1e-12)
        weight_sum += weight
    acc /= weight_sum
    # The table is lit from above like the object: its baked shade is folded into the texture.
    gray = 32.0 + 18.0 * acc
    tint = np.array([1.0, 0.97, 0.93])   # a faint warm tint, so channels are not identical
    rgb = np.clip(gray[..., None] * tint, 3, 75)
    out = np.ascontiguousarray(rgb.round().astype(np.uint8))
    out.setflags(write=False)   # cached and shared
    return out


def _table_mesh(pr, table: TableConfig, texture: np.ndarray):
    cx, cy = table.center_m
    hx, hy = table.size_m[0] / 2, table.size_m[1] / 2
    z = table.z_m
    positions = np.array([[cx - hx, cy - hy, z], [cx + hx, cy - hy, z],
                          [cx + hx, cy + hy, z], [cx - hx, cy + hy, z]], np.float32)
    # The texture tiles (the sampler repeats it), so a large table keeps fine texels.
    uv = (positions[:, :2] / table.texture_tile_m).astype(np.float32)
    normals = np.tile(np.array([0, 0, 1], np.float32), (4, 1))
    faces = np.array([[0, 1, 2], [0, 2, 3]], np.uint32)
    sampler = pr.Sampler(magFilter=pr.constants.GLTF.LINEAR, minFilter=pr.constants.GLTF.LINEAR_MIPMAP_LINEAR,
                         wrapS=pr.constants.GLTF.REPEAT, wrapT=pr.constants.GLTF.REPEAT)
    material = pr.MetallicRoughnessMaterial(
        baseColorTexture=pr.Texture(source=texture, source_channels="RGB", sampler=sampler),
        metallicFactor=0.0, roughnessFactor=1.0,
    )
    prim = pr.Primitive(positions=positions, normals=normals, texcoord_0=uv, indices=faces,
                        material=material)
    return pr.Mesh(primitives=[prim])


@dataclass(frozen=True, eq=False)
class TexturedPlane:
    """A printed sheet lying in the scene (a calibration board): an RGB texture over a ``size_m`` rectangle
    of the plane frame's x-y plane, the texture's first pixel at the frame's origin, its columns along x and
    its rows along y. It faces the plane's -z side (a board's z points into the table)."""

    texture: np.ndarray          # H×W×3 uint8
    world_T_plane: np.ndarray
    size_m: tuple[float, float]


def _plane_mesh(pr, plane: TexturedPlane):
    w, h = plane.size_m
    local = np.array([[0.0, 0.0, 0.0], [w, 0.0, 0.0], [w, h, 0.0], [0.0, h, 0.0]])
    T = np.asarray(plane.world_T_plane, dtype=np.float64)
    positions = (local @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
    uv = np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]], np.float32)   # pyrender: v = 0 is the last row
    normals = np.tile((-T[:3, 2]).astype(np.float32), (4, 1))
    faces = np.array([[0, 2, 1], [0, 3, 2]], np.uint32)     # counter-clockwise seen from the -z side
    sampler = pr.Sampler(magFilter=pr.constants.GLTF.LINEAR, minFilter=pr.constants.GLTF.LINEAR_MIPMAP_LINEAR,
                         wrapS=pr.constants.GLTF.CLAMP_TO_EDGE, wrapT=pr.constants.GLTF.CLAMP_TO_EDGE)
    material = pr.MetallicRoughnessMaterial(
        baseColorTexture=pr.Texture(source=plane.texture, source_channels="RGB", sampler=sampler),
        metallicFactor=0.0, roughnessFactor=1.0, doubleSided=True)
    return pr.Mesh(primitives=[pr.Primitive(positions=positions, normals=normals, texcoord_0=uv, indices=faces,
                                            material=material)])


def face_shades(world_normals: np.ndarray) -> np.ndarray:
    """Lambertian shade in [0, 1] of faces with these unit world normals under the fixed lights."""
    shade = np.full(len(world_normals), AMBIENT)
    for direction, weight in LIGHTS:
        to_light = -np.asarray(direction, np.float64) / np.linalg.norm(direction)
        shade += weight * np.clip(world_normals @ to_light, 0.0, None)
    return np.clip(shade, 0.0, 1.0)


def _object_mesh(pr, visual_mesh: trimesh.Trimesh, world_T_obj: np.ndarray):
    plain = trimesh.Trimesh(vertices=visual_mesh.vertices, faces=visual_mesh.faces, process=False)
    normals_world = plain.face_normals @ np.asarray(world_T_obj)[:3, :3].T
    rgb = face_shades(normals_world)[:, None] * OBJECT_RGB
    colors = np.column_stack([np.round(255 * rgb), np.full(len(rgb), 255)]).astype(np.uint8)
    plain.visual = trimesh.visual.ColorVisuals(plain, face_colors=colors)
    return pr.Mesh.from_trimesh(plain, smooth=False)


class CameraView:
    """One camera's own copy of the scene, its pinhole camera node and its offscreen renderer."""

    def __init__(self, slot: str, visual_mesh: trimesh.Trimesh, world_T_obj: np.ndarray, table: TableConfig,
                 texture: np.ndarray, K: np.ndarray, width: int, height: int,
                 znear: float = 0.005, zfar: float = 5.0, clutter=(), planes=()):
        pr = render.pyrender()
        self.width, self.height = int(width), int(height)
        self._flags = pr.RenderFlags.FLAT
        self.scene = pr.Scene(bg_color=[0.0, 0.0, 0.0, 1.0])
        self.scene.add(_table_mesh(pr, table, texture))
        self.object_node = self.scene.add(_object_mesh(pr, visual_mesh, world_T_obj),
                                          pose=np.asarray(world_T_obj))
        for mesh, world_T_mesh in clutter:   # other objects on the table, painted like the target
            self.scene.add(_object_mesh(pr, mesh, world_T_mesh), pose=np.asarray(world_T_mesh))
        for plane in planes:   # printed sheets (a calibration board), TexturedPlane
            self.scene.add(_plane_mesh(pr, plane))
        self.camera_node = self.scene.add(render.intrinsics_camera(K, znear, zfar), pose=np.eye(4))
        self.renderer = pooled_renderer(slot, self.width, self.height)

    def render(self, world_T_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """RGB uint8 and depth (m along the optical axis, 0 where empty) from ``world_T_cam`` (OpenCV)."""
        if self.scene is None:
            raise RuntimeError("CameraView.render after close()")
        self.scene.set_pose(self.camera_node, render.gl_pose(world_T_cam))
        with _pool_lock:
            color, depth = self.renderer.render(self.scene, flags=self._flags)
        return np.ascontiguousarray(color[..., :3]), depth

    def close(self) -> None:
        """Drop the scene; its GPU buffers are freed when the pooled renderer next draws another scene."""
        self.scene = None
