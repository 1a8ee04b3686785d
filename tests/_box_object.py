"""A plain box object for sim tests: an ObjectModel stand-in without the object library."""

from dataclasses import dataclass

import trimesh

from vtloc.frontends.object_model import ObjectConfig


@dataclass
class BoxObject:
    config: ObjectConfig
    mesh: trimesh.Trimesh
    visual_mesh: trimesh.Trimesh


def box_object(size=(0.1, 0.04, 0.02)) -> BoxObject:
    mesh = trimesh.creation.box(size)
    mesh.apply_translation((0.0, 0.0, size[2] / 2))
    cfg = ObjectConfig(name="box", source="test", bbox_m=size, contact_point_m=(0.0, 0.0, size[2]))
    return BoxObject(cfg, mesh, mesh)
