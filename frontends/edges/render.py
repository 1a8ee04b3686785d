"""Shaded renders of a matte white mesh on black, for edge tests, the edge bench and the paper's method.

The paper painted its objects matte white on a black background. pyrender's lit pipeline
on this headless Mesa gives ambient light only, so vertices are shaded here in numpy (Lambert against a
light fixed in the camera frame) and drawn with pyrender's unlit FLAT mode, which interpolates vertex
colours. The mesh is first split at creases sharper than 30° (``trimesh.graph.smooth_shade``), so curved
surfaces shade smoothly (no facet edges for Canny to find) while creases show as steps of brightness
and the silhouette as the step to black.
"""

from __future__ import annotations

import numpy as np
import trimesh

from vtloc.frontends.core import render

DEFAULT_LIGHT_CAM = (-0.3, 0.4, 1.0)   # direction the light travels: into the scene, from up-left
AMBIENT = 0.25
CREASE_DEG = 30.0

_smooth_cache: dict[int, tuple[object, trimesh.Trimesh]] = {}


def _smooth(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The mesh split at creases, cached per mesh object (the paper's method renders it many times)."""
    hit = _smooth_cache.get(id(mesh))
    if hit is not None and hit[0] is mesh:
        return hit[1]
    if len(_smooth_cache) > 16:
        _smooth_cache.clear()
    smooth = trimesh.graph.smooth_shade(mesh, angle=np.radians(CREASE_DEG))
    _smooth_cache[id(mesh)] = (mesh, smooth)
    return smooth


def shaded_view(mesh, cam_T_obj: np.ndarray, K: np.ndarray, width: int, height: int,
                light_cam=DEFAULT_LIGHT_CAM, ambient: float = AMBIENT) -> tuple[np.ndarray, np.ndarray]:
    """RGB uint8 and depth (m, 0 where empty) of ``mesh`` at ``cam_T_obj``, white Lambertian on black."""
    pr = render.pyrender()
    T = np.asarray(cam_T_obj, dtype=np.float64)
    light = np.asarray(light_cam, dtype=np.float64)
    light = light / np.linalg.norm(light)
    smooth = _smooth(mesh)
    normals_cam = smooth.vertex_normals @ T[:3, :3].T
    shade = ambient + (1.0 - ambient) * np.clip(-(normals_cam @ light), 0.0, 1.0)
    grey = np.round(255 * shade).astype(np.uint8)
    colored = trimesh.Trimesh(smooth.vertices, smooth.faces, process=False,
                              vertex_colors=np.column_stack([grey, grey, grey, np.full_like(grey, 255)]))
    scene = pr.Scene(bg_color=[0, 0, 0, 0])
    scene.add(pr.Mesh.from_trimesh(colored, smooth=True), pose=T)
    scene.add(render.intrinsics_camera(K), pose=render.CV_T_GL)
    return render.render_color_depth(scene, width, height, flags=pr.RenderFlags.FLAT)
