"""Fixtures shared by the whole suite: the default rig, a plain box object and a synthetic edge scene.

Each test folder mirrors a package; its own ``conftest.py`` adds what only that folder shares.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from vtloc.frontends.core.poses import inverse, look_at
from vtloc.frontends.core.rig import RigConfig, load_rig
from vtloc.frontends.objects.model import ObjectConfig


@pytest.fixture(scope="session")
def rig() -> RigConfig:
    """The default rig (``configs/rig/ur5e_collocated.yaml``); frozen, so one load serves every test."""
    return load_rig()


@dataclass
class BoxObject:
    """An ``ObjectModel`` stand-in without the object library: a plain box resting on z = 0."""

    config: ObjectConfig
    mesh: trimesh.Trimesh
    visual_mesh: trimesh.Trimesh


def make_box_object(size=(0.1, 0.04, 0.02)) -> BoxObject:
    mesh = trimesh.creation.box(size)
    mesh.apply_translation((0.0, 0.0, size[2] / 2))
    cfg = ObjectConfig(name="box", source="test", bbox_m=size, contact_point_m=(0.0, 0.0, size[2]))
    return BoxObject(cfg, mesh, mesh)


@pytest.fixture(scope="session")
def box_object():
    """A factory of plain box objects: ``box_object(size=(x, y, z))``."""
    return make_box_object


def l_prism() -> trimesh.Trimesh:
    """An extruded L-shaped polygon, 60 × 40 mm and 12 mm high, resting on z = 0 (no symmetry)."""
    outline = np.array([(0, 0), (0.06, 0), (0.06, 0.015), (0.02, 0.015), (0.02, 0.04), (0, 0.04)])
    fan = np.array([(0, 1, 2), (0, 2, 3), (0, 3, 4), (0, 4, 5)])   # counter-clockwise, inside the L
    mesh = trimesh.creation.extrude_triangulation(outline, fan, 0.012)
    mesh.apply_translation([-0.03, -0.02, 0.0])
    return mesh


@dataclass
class EdgeScene:
    """A noisy render of the L prism at 0.32 m, its colour edges, depth and the true pose."""

    K: np.ndarray
    mesh: trimesh.Trimesh
    model: object            # frontends.edges.model.EdgeModel
    edges: object            # frontends.edges.images.EdgeImage
    depth_m: np.ndarray
    cam_T_obj: np.ndarray    # the truth
    up_cam: np.ndarray

    def errors(self, cam_T_obj: np.ndarray) -> tuple[float, float, float]:
        """(lateral mm, along the optical axis mm, rotation deg) of a solve against the truth."""
        dt = cam_T_obj[:3, 3] - self.cam_T_obj[:3, 3]
        rot = Rotation.from_matrix(self.cam_T_obj[:3, :3].T @ cam_T_obj[:3, :3]).magnitude()
        return np.linalg.norm(dt[:2]) * 1e3, abs(dt[2]) * 1e3, np.degrees(rot)


@pytest.fixture(scope="session")
def edge_scene() -> EdgeScene:
    from vtloc.frontends.edges.images import color_edges
    from vtloc.frontends.edges.model import EdgeModel
    from vtloc.frontends.edges.render import shaded_view

    K = np.array([[457.0, 0.0, 319.5], [0.0, 457.0, 239.5], [0.0, 0.0, 1.0]])
    mesh = l_prism()
    world_T_obj = np.eye(4)
    world_T_obj[:3, :3] = Rotation.from_euler("z", 20, degrees=True).as_matrix()
    world_T_cam = look_at([0.03, -0.02, 0.32], [0.005, 0.0, 0.0], up=(0.0, 1.0, 0.0))
    cam_T_obj = inverse(world_T_cam) @ world_T_obj
    rgb, depth = shaded_view(mesh, cam_T_obj, K, 640, 480)
    noisy = np.clip(rgb + np.random.default_rng(0).normal(0, 2.0, rgb.shape), 0, 255).astype(np.uint8)
    up_cam = world_T_cam[:3, :3].T @ [0.0, 0.0, 1.0]
    return EdgeScene(K, mesh, EdgeModel(mesh), color_edges(noisy), np.where(depth > 0, depth, np.nan), cam_T_obj,
                     up_cam)
