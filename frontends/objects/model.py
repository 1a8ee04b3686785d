"""Object descriptions: the known mesh, its default contact point and its symmetry.

An object config lives in ``configs/objects/<name>.yaml``. The mesh frame ``obj`` has z up when the
object rests on the table in its default placement; units are metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from vtloc.frontends.core import typed_config
from vtloc.frontends.core.typed_config import check_number

Symmetry = Literal["none", "c2_x", "c2_y", "c2_z", "cinf_x", "cinf_y", "cinf_z"]
# What a touch there can constrain: relief in two directions (6 DoF), one linear feature such as an edge,
# groove or rib (5), nothing but the surface (3), or a periodic pattern longer than the gel window.
ContactKind = Literal["textured", "ridge", "flat", "repetitive"]


MAX_OBJECT_M = 2.0      # the largest object a hand-mounted GelSight localizes


def _unit(v, key: str) -> None:
    n = np.asarray(v, dtype=np.float64)
    if not np.all(np.isfinite(n)) or not np.isclose(np.linalg.norm(n), 1.0, atol=1e-3):
        raise ValueError(f"{key}: must be a unit vector, got {typed_config.fmt(v)}")


def _near(point, bbox_m, key: str) -> None:
    """A point on the object lies within its bounding box's diagonal of the origin (a generous bound: the
    origin is inside or on the box), so a point in the wrong units or frame is refused."""
    reach = float(np.linalg.norm(bbox_m))
    distance = float(np.linalg.norm(np.asarray(point, dtype=np.float64)))
    if not distance <= reach:
        raise ValueError(f"{key}: {typed_config.fmt(point)} is {distance:.4g} m from the origin of an object "
                         f"{typed_config.fmt(bbox_m)} m in size (at most {reach:.3g} m): not on the object")


@dataclass(frozen=True)
class ContactConfig:
    """A named touch point for tests and benchmarks, in the obj frame.

    ``point_m`` lies on the relief-free surface; the relief there stays within ``relief_mm`` of it.
    """

    name: str
    point_m: tuple[float, float, float]
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)   # outward surface normal
    kind: ContactKind = "textured"
    relief_mm: float = 0.0                 # peak-to-valley height of the patch's relief (0: none)
    period_mm: float | None = None         # the pattern's period, for repetitive patches
    period_dir: tuple[float, float, float] | None = None   # the direction it repeats along (obj frame)

    def __post_init__(self):
        key = f"contacts.{self.name}"
        check_number(self, "point_m", -MAX_OBJECT_M, MAX_OBJECT_M, label=f"{key}.point_m")
        _unit(self.normal, f"{key}.normal")
        check_number(self, "relief_mm", 0, 100.0, label=f"{key}.relief_mm")
        if self.period_mm is not None:
            check_number(self, "period_mm", 0, 1000.0, lo_open=True, label=f"{key}.period_mm")
        if self.period_dir is not None:
            _unit(self.period_dir, f"{key}.period_dir")


@dataclass(frozen=True)
class ObjectConfig:
    name: str
    source: str                                   # "procedural:<kind>", "ycb:<id>" or a mesh file path
    bbox_m: tuple[float, float, float]            # expected axis-aligned extents of the mesh in obj
    contact_point_m: tuple[float, float, float]   # default touch point on the surface, obj frame
    contact_normal: tuple[float, float, float] = (0.0, 0.0, 1.0)  # outward normal there
    symmetry: Symmetry = "none"
    description: str = ""
    contacts: tuple[ContactConfig, ...] = ()      # named touch points (benchmark patches), default first

    def __post_init__(self):
        check_number(self, "bbox_m", 0, MAX_OBJECT_M, lo_open=True)
        check_number(self, "contact_point_m", -MAX_OBJECT_M, MAX_OBJECT_M)
        _near(self.contact_point_m, self.bbox_m, "contact_point_m")
        _unit(self.contact_normal, "contact_normal")
        names = [c.name for c in self.contacts]
        if len(set(names)) != len(names):
            raise ValueError(f"contacts: names must be unique, got {names}")
        for c in self.contacts:
            _near(c.point_m, self.bbox_m, f"contacts.{c.name}.point_m")

    def contact(self, name: str) -> ContactConfig:
        """The named contact; a ValueError lists the known names."""
        for c in self.contacts:
            if c.name == name:
                return c
        raise ValueError(f"object {self.name!r} has no contact {name!r} (known: {[c.name for c in self.contacts]})")


def load_object_config(name_or_path: str | Path) -> ObjectConfig:
    """Load ``configs/objects/<name>.yaml`` or a YAML path."""
    return typed_config.load_yaml(ObjectConfig, typed_config.resolve_config("objects", name_or_path))
