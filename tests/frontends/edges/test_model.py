"""Model edge samples, their visibility, and the coarse initial pose."""

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from vtloc.frontends.core.errors import MeshError
from vtloc.frontends.core.poses import inverse, look_at
from vtloc.frontends.edges.coarse import coarse_poses
from vtloc.frontends.edges.images import color_edges
from vtloc.frontends.edges.model import BOUNDARY, SHARP, SMOOTH, EdgeModel
from vtloc.frontends.edges.render import shaded_view

K = np.array([[457.0, 0.0, 319.5], [0.0, 457.0, 239.5], [0.0, 0.0, 1.0]])


def test_box_edges_are_sharp_and_sampled_at_the_spacing():
    box = trimesh.creation.box((0.04, 0.02, 0.01))
    model = EdgeModel(box, spacing_m=0.001)
    assert np.all(model.samples.kinds == SHARP)              # 90° creases only; diagonals dropped
    perimeter = 4 * (0.04 + 0.02 + 0.01)
    assert abs(len(model.samples) - perimeter / 0.001) <= 12
    # directions run along the box axes
    assert np.allclose(np.sort(np.abs(model.samples.directions), axis=1)[:, :2], 0.0, atol=1e-9)


def test_cylinder_has_smooth_silhouette_edges_and_an_open_tube_has_boundaries():
    cyl = trimesh.creation.cylinder(radius=0.005, height=0.05, sections=32)
    kinds = EdgeModel(cyl).samples.kinds
    assert (kinds == SMOOTH).sum() > 0 and (kinds == SHARP).sum() > 0
    tube = trimesh.Trimesh(cyl.vertices, cyl.faces[: len(cyl.faces) // 2], process=True)
    assert (EdgeModel(tube).samples.kinds == BOUNDARY).sum() > 0
    with pytest.raises(MeshError):
        EdgeModel(trimesh.Trimesh())


@pytest.mark.parametrize("renderer", ["splat", "pyrender"])
def test_cube_seen_from_a_corner_shows_nine_of_twelve_edges(renderer):
    cube = trimesh.creation.box((0.03, 0.03, 0.03))
    model = EdgeModel(cube, spacing_m=0.001)
    cam_T_obj = inverse(look_at([0.2, 0.2, 0.2], [0.0, 0.0, 0.0]))
    idx = model.visible(cam_T_obj, K, 640, 480, renderer=renderer)
    # The three edges at the hidden corner (-,-,-) are behind the cube: 9/12 of the samples remain.
    assert abs(len(idx) / len(model.samples) - 9 / 12) < 0.03
    hidden = np.all(model.samples.points[idx] < -0.014, axis=1)
    assert not hidden.any()
    outline = model.silhouette(idx, cam_T_obj)
    assert 0.3 < outline.mean() < 0.9                          # six outline edges, three creases


def test_coarse_poses_recover_yaw_and_position_of_a_box_from_above():
    box = trimesh.creation.box((0.08, 0.02, 0.015))
    box.apply_translation([0, 0, 0.0075])                    # resting on the table, z up
    model = EdgeModel(box)
    world_T_obj = np.eye(4)
    world_T_obj[:3, :3] = Rotation.from_euler("z", 35, degrees=True).as_matrix()
    world_T_cam = look_at([0.01, -0.005, 0.3], [0.01, -0.005, 0.0], up=(0.0, 1.0, 0.0))
    cam_T_obj = inverse(world_T_cam) @ world_T_obj
    rgb, depth = shaded_view(box, cam_T_obj, K, 640, 480)
    edges = color_edges(rgb)
    up_cam = world_T_cam[:3, :3].T @ [0.0, 0.0, 1.0]
    for depth_m in (np.where(depth > 0, depth, np.nan), None):   # aligned depth, then extent-based
        poses = coarse_poses(edges, K, model, depth_m=depth_m, up_cam=up_cam)
        assert len(poses) == 2
        errs = []
        for T in poses:
            dR = Rotation.from_matrix(cam_T_obj[:3, :3].T @ T[:3, :3]).magnitude()
            errs.append(min(dR, abs(np.pi - dR)))            # the box is symmetric under a half turn
            assert np.linalg.norm(T[:2, 3] - cam_T_obj[:2, 3]) < 0.004
            assert abs(T[2, 3] - cam_T_obj[2, 3]) < 0.02
        assert max(np.degrees(errs)) < 3.0
