"""Shaded renders of a matte white mesh on black, for edge tests, the edge bench and the paper's method.

The paper painted its objects matte white on a black background (DESIGN §7.1). pyrender's lit pipeline
on this headless Mesa gives ambient light only, so faces are shaded here in numpy (Lambert against a
light fixed in the camera frame) and drawn with pyrender's unlit FLAT mode. Creases then show as steps
of brightness and the silhouette as the step to black, which is what Canny needs.
"""

from __future__ import annotations

import numpy as np

from . import render

DEFAULT_LIGHT_CAM = (-0.3, 0.4, 1.0)   # direction the light travels: into the scene, from up-left
AMBIENT = 0.25


def shaded_view(mesh, cam_T_obj: np.ndarray, K: np.ndarray, width: int, height: int,
                light_cam=DEFAULT_LIGHT_CAM, ambient: float = AMBIENT) -> tuple[np.ndarray, np.ndarray]:
    """RGB uint8 and depth (m, 0 where empty) of ``mesh`` at ``cam_T_obj``, white Lambertian on black."""
    pr = render.pyrender()
    T = np.asarray(cam_T_obj, dtype=np.float64)
    light = np.asarray(light_cam, dtype=np.float64)
    light = light / np.linalg.norm(light)
    normals_cam = mesh.face_normals @ T[:3, :3].T
    shade = ambient + (1.0 - ambient) * np.clip(-(normals_cam @ light), 0.0, 1.0)
    grey = np.round(255 * shade).astype(np.uint8)
    colored = mesh.copy()
    colored.visual.face_colors = np.column_stack([grey, grey, grey, np.full_like(grey, 255)])
    scene = pr.Scene(bg_color=[0, 0, 0, 0])
    scene.add(pr.Mesh.from_trimesh(colored, smooth=False), pose=T)
    scene.add(render.intrinsics_camera(K), pose=render.CV_T_GL)
    return render.render_color_depth(scene, width, height, flags=pr.RenderFlags.FLAT)
