"""Headless pyrender access shared by the simulator and the model-based frontends.

pyrender 0.1.45 needs two fixes here: EGL must be chosen before OpenGL is imported, and with numpy 2 it
crashes in ``Mesh.bounds`` on the removed ``np.infty``. Both are applied once, in ``pyrender()``.
Camera poses are given as OpenCV optical frames (x right, y down, z forward) and converted here.
"""

from __future__ import annotations

import logging
import os
import threading

import numpy as np

log = logging.getLogger(__name__)

# OpenCV optical frame → OpenGL camera frame (x right, y up, z backward).
CV_T_GL = np.diag([1.0, -1.0, -1.0, 1.0])

_lock = threading.Lock()
_renderers: dict[tuple[int, int], object] = {}


def pyrender():
    """Import pyrender with EGL selected and the numpy-2 shim applied."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    if not hasattr(np, "infty"):
        np.infty = np.inf  # noqa: NPY201 -- pyrender 0.1.45 still uses the alias numpy 2 removed
    import pyrender as _pyrender

    _disable_msaa(_pyrender)
    return _pyrender


def _disable_msaa(pr) -> None:
    """Render single-sampled, so every pixel is sampled at its centre.

    pyrender hard-codes 4× MSAA and resolves depth with GL_NEAREST, which on Mesa returns sample 0,
    a quarter pixel off centre: depth and colour would then disagree and silhouettes shift by
    (-0.125, +0.375) px. Single sampling makes colour and depth exact and identical on every driver.
    """
    mod = pr.renderer
    if getattr(mod, "_vtloc_single_sample", False):
        return
    original = mod.glRenderbufferStorageMultisample

    def single_sample(target, _samples, internal_format, width, height):
        return original(target, 0, internal_format, width, height)

    mod.glRenderbufferStorageMultisample = single_sample
    mod._vtloc_single_sample = True


def gl_pose(world_T_cam_cv: np.ndarray) -> np.ndarray:
    """The pyrender node pose of a camera whose OpenCV optical frame is ``world_T_cam_cv``."""
    return np.asarray(world_T_cam_cv, dtype=np.float64) @ CV_T_GL


def intrinsics_camera(K: np.ndarray, znear: float = 0.01, zfar: float = 10.0):
    """A pyrender camera matching OpenCV intrinsics, pixel centres at integer coordinates.

    pyrender places the principal point in window coordinates, whose origin is the corner of the first
    pixel, so the OpenCV principal point shifts by half a pixel.
    """
    pr = pyrender()
    return pr.IntrinsicsCamera(
        fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]) + 0.5, cy=float(K[1, 2]) + 0.5,
        znear=znear, zfar=zfar,
    )


def offscreen(width: int, height: int):
    """A cached offscreen renderer for one image size (creating EGL contexts is slow)."""
    with _lock:
        key = (int(width), int(height))
        if key not in _renderers:
            _renderers[key] = pyrender().OffscreenRenderer(viewport_width=key[0], viewport_height=key[1])
        return _renderers[key]


def render_depth(scene, width: int, height: int) -> np.ndarray:
    """Depth (m along the optical axis, 0 where empty) of a scene that already holds its camera."""
    pr = pyrender()
    return offscreen(width, height).render(scene, flags=pr.RenderFlags.DEPTH_ONLY)


def render_color_depth(scene, width: int, height: int, flags=None) -> tuple[np.ndarray, np.ndarray]:
    """RGB uint8 and depth (m, 0 where empty) of a scene that already holds its camera and lights."""
    pr = pyrender()
    flags = pr.RenderFlags.NONE if flags is None else flags
    color, depth = offscreen(width, height).render(scene, flags=flags)
    return np.ascontiguousarray(color[..., :3]), depth


def orthographic_depth(mesh, cam_T_obj: np.ndarray, width: int, height: int, pixmm: float,
                       znear: float = 1e-4, zfar: float = 1.0) -> np.ndarray:
    """Orthographic depth (m along z, 0 where empty) of ``mesh`` at ``cam_T_obj`` with pixmm mm per pixel.

    The image centre is on the optical axis; pixel (u, v) sees x = (u - (W-1)/2)·pixmm, y likewise.
    """
    pr = pyrender()
    scene = pr.Scene(bg_color=[0, 0, 0, 0])
    scene.add(pr.Mesh.from_trimesh(mesh, smooth=False), pose=np.asarray(cam_T_obj, dtype=np.float64))
    half_w_m = width * pixmm / 2000.0
    half_h_m = height * pixmm / 2000.0
    cam = pr.OrthographicCamera(xmag=half_w_m, ymag=half_h_m, znear=znear, zfar=zfar)
    scene.add(cam, pose=CV_T_GL)
    d = render_depth(scene, width, height)
    # pyrender linearizes every depth buffer as if perspective; undo that and apply the orthographic map.
    hit = d > 0
    z_ndc = (zfar + znear - 2.0 * znear * zfar / d[hit]) / (zfar - znear)
    out = np.zeros_like(d)
    out[hit] = znear + 0.5 * (z_ndc + 1.0) * (zfar - znear)
    return out
