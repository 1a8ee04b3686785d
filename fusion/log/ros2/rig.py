"""The rig of a bag: the map's rig file, completed and corrected from what the bag itself says.

Intrinsics (image size, focal lengths, principal point, distortion) come from each bound camera's
``camera_info``; the rig's own are kept only where the bag has none. ``hand_T_cam`` comes from the rig,
or from /tf_static (hand frame → the camera's optical frame) where the rig leaves it out or the map asks
for it (``extrinsics: tf_static``). A camera the map binds that the rig does not list is added from the
bag alone. The rig file may therefore leave those keys out; anything still missing is refused by name.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from vtloc.frontends.core import typed_config
from vtloc.frontends.core.errors import ConfigError
from vtloc.frontends.core.rig import RigConfig

_INTRINSICS = ("width", "height", "fx", "fy", "cx", "cy", "distortion")


def rig_source(name_or_path: str | Path) -> tuple[Path, dict]:
    """The rig file and its raw mapping (keys may be missing; ``bag_rig`` completes them)."""
    path = typed_config.resolve_config("rig", name_or_path)
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read the rig: {exc}") from exc
    if not isinstance(data, dict) or not isinstance(data.get("cameras", []), list):
        raise ConfigError(f"{path}: a rig is a mapping with a 'cameras' list")
    return path, data


def pose_config(T: np.ndarray) -> dict:
    """A 4×4 as the rig's ``{translation_m, rpy_deg}`` (extrinsic x-y-z, as ``PoseConfig`` reads it)."""
    rpy = Rotation.from_matrix(np.asarray(T)[:3, :3]).as_euler("xyz", degrees=True)
    return {"translation_m": [float(v) for v in np.asarray(T)[:3, 3]], "rpy_deg": [float(v) for v in rpy]}


def bag_rig(path: Path, data: dict, cameras: dict[str, dict], notes: list[str]) -> RigConfig:
    """The rig from ``data`` (the file at ``path``) with, per bound camera, ``cameras[name]`` =
    ``{"intrinsics": dict | None, "hand_T_cam": 4×4 | None, "prefer_tf": bool, "has_depth": bool}``.

    ``notes`` gets a line for every value taken from the bag instead of the rig."""
    data = dict(data)
    entries = [dict(c) for c in data.get("cameras", [])]
    by_name = {c.get("name"): c for c in entries}
    for name, found in cameras.items():
        entry = by_name.get(name)
        if entry is None:
            entry = {"name": name, "has_depth": bool(found["has_depth"])}
            entries.append(entry)
            by_name[name] = entry
            notes.append(f"camera {name}: not in the rig {path.name}; taken from the bag alone")
        intr = found["intrinsics"]
        if intr is not None:
            changed = [k for k in _INTRINSICS if k in entry and entry[k] != intr[k]
                       and not (k == "distortion" and list(entry[k]) == list(intr[k]))]
            if changed:
                notes.append(f"camera {name}: {', '.join(changed)} from camera_info instead of the rig")
            entry.update(intr)
        else:
            missing = [k for k in _INTRINSICS if k not in entry and k != "distortion"]
            if missing:
                raise ConfigError(f"camera {name}: the bag has no camera_info and the rig {path} gives no "
                                  f"{', '.join(missing)}")
        if found["prefer_tf"] or "hand_T_cam" not in entry:
            T = found["hand_T_cam"]
            if T is None:
                raise ConfigError(f"camera {name}: no hand_T_cam in the rig {path} and no /tf_static transform "
                                  f"from the hand to the camera's frame")
            entry["hand_T_cam"] = pose_config(T)
            notes.append(f"camera {name}: hand_T_cam from /tf_static")
    data["cameras"] = entries
    return typed_config.from_dict(RigConfig, data, source=f"{path} completed from the bag")
