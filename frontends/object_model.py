"""Object descriptions: the known mesh, its default contact point and its symmetry (DESIGN §5.3, §7.1).

An object config lives in ``configs/objects/<name>.yaml``. The mesh frame ``obj`` has z up when the
object rests on the table in its default placement; units are metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from . import typed_config

Symmetry = Literal["none", "c2_x", "c2_y", "c2_z", "cinf_x", "cinf_y", "cinf_z"]


@dataclass(frozen=True)
class ObjectConfig:
    name: str
    source: str                                   # "procedural:<kind>", "ycb:<id>" or a mesh file path
    bbox_m: tuple[float, float, float]            # expected axis-aligned extents of the mesh in obj
    contact_point_m: tuple[float, float, float]   # default touch point on the surface, obj frame
    contact_normal: tuple[float, float, float] = (0.0, 0.0, 1.0)  # outward normal there
    symmetry: Symmetry = "none"
    description: str = ""

    def __post_init__(self):
        if any(not e > 0 for e in self.bbox_m):
            raise ValueError(f"bbox_m: extents must be positive, got {list(self.bbox_m)}")
        n = np.asarray(self.contact_normal, dtype=np.float64)
        if not np.isclose(np.linalg.norm(n), 1.0, atol=1e-3):
            raise ValueError(f"contact_normal: must be a unit vector, got {list(self.contact_normal)}")


def load_object_config(name_or_path: str | Path) -> ObjectConfig:
    """Load ``configs/objects/<name>.yaml`` or a YAML path."""
    return typed_config.load_yaml(ObjectConfig, typed_config.resolve_config("objects", name_or_path))
