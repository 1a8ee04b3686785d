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

Symmetry = Literal["none", "c2_x", "c2_y", "c2_z", "cinf_x", "cinf_y", "cinf_z"]
# What a touch there can constrain: relief in two directions (6 DoF), one linear feature such as an edge,
# groove or rib (5), nothing but the surface (3), or a periodic pattern longer than the gel window.
ContactKind = Literal["textured", "ridge", "flat", "repetitive"]


def _unit(v, key: str) -> None:
    n = np.asarray(v, dtype=np.float64)
    if not np.isclose(np.linalg.norm(n), 1.0, atol=1e-3):
        raise ValueError(f"{key}: must be a unit vector, got {list(v)}")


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
        _unit(self.normal, f"contacts.{self.name}.normal")
        if self.relief_mm < 0:
            raise ValueError(f"contacts.{self.name}.relief_mm: must be >= 0, got {self.relief_mm}")
        if self.period_mm is not None and not self.period_mm > 0:
            raise ValueError(f"contacts.{self.name}.period_mm: must be positive, got {self.period_mm}")
        if self.period_dir is not None:
            _unit(self.period_dir, f"contacts.{self.name}.period_dir")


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
        if any(not e > 0 for e in self.bbox_m):
            raise ValueError(f"bbox_m: extents must be positive, got {list(self.bbox_m)}")
        _unit(self.contact_normal, "contact_normal")
        names = [c.name for c in self.contacts]
        if len(set(names)) != len(names):
            raise ValueError(f"contacts: names must be unique, got {names}")

    def contact(self, name: str) -> ContactConfig:
        """The named contact; a ValueError lists the known names."""
        for c in self.contacts:
            if c.name == name:
                return c
        raise ValueError(f"object {self.name!r} has no contact {name!r} (known: {[c.name for c in self.contacts]})")


def load_object_config(name_or_path: str | Path) -> ObjectConfig:
    """Load ``configs/objects/<name>.yaml`` or a YAML path."""
    return typed_config.load_yaml(ObjectConfig, typed_config.resolve_config("objects", name_or_path))
