"""UR forward kinematics, for bags whose arm pose comes as ``/joint_states``.

The chain is the one the UR ROS 2 description builds: ``base_link``, turned by π about z into the
controller's base frame, then six revolute joints, each at its fixed origin and turning about its own z,
then ``tool0``. The UR5e's defaults are its published DH parameters; a kinematics file gives the joint
origins of a calibrated arm, either as the description's ``kinematics:`` YAML (``default_kinematics.yaml``
or the output of ``ur_calibration``: per joint ``x y z roll pitch yaw``) or as DH tables
``dh: {a: [...], d: [...], alpha: [...]}`` (metres, radians). ``URKinematics.fk(q)`` is
``base_link_T_tool0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from vtloc.frontends.core.errors import ConfigError
from vtloc.frontends.core.poses import make_pose

# The order of the URDF (and of ``RobotState.joints_rad``); the driver's /joint_states uses another.
JOINT_NAMES = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
               "wrist_3_joint")
UR5E_DH = {"a": (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0), "d": (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996),
           "alpha": (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)}
_YAML_JOINTS = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
_ORIGIN_KEYS = ("x", "y", "z", "roll", "pitch", "yaw")


def _rz(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def _rx(alpha: float) -> np.ndarray:
    c, s = math.cos(alpha), math.sin(alpha)
    return np.array([[1.0, 0.0, 0.0, 0.0], [0.0, c, -s, 0.0], [0.0, s, c, 0.0], [0.0, 0.0, 0.0, 1.0]])


def _origin(x, y, z, roll, pitch, yaw) -> np.ndarray:
    """A URDF joint origin: translation, then fixed-axis roll, pitch, yaw."""
    return make_pose(Rotation.from_euler("xyz", [roll, pitch, yaw]).as_matrix(), [x, y, z])


BASE_LINK_T_BASE = _rz(math.pi)                       # base_link is REP-103; the controller's x points back
# wrist_3_link -> flange -> tool0 in the description: the two turns cancel, tool0 is the DH end frame
_WRIST3_T_TOOL0 = _origin(0, 0, 0, 0, -math.pi / 2, -math.pi / 2) @ _origin(0, 0, 0, math.pi / 2, 0, math.pi / 2)


@dataclass(frozen=True)
class URKinematics:
    """Six joint origins (4×4 each, in the previous link's frame) of a UR arm."""

    origins: tuple[np.ndarray, ...]
    source: str = "ur5e"

    def fk(self, joints_rad) -> np.ndarray:
        """``base_link_T_tool0`` at the joint angles (URDF order, radians)."""
        q = np.asarray(joints_rad, dtype=np.float64)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise ValueError(f"expected 6 finite joint angles, got {q.shape}")
        T = BASE_LINK_T_BASE.copy()
        for origin, theta in zip(self.origins, q):
            T = T @ origin @ _rz(theta)
        return T @ _WRIST3_T_TOOL0


def from_dh(a, d, alpha, source: str = "dh") -> URKinematics:
    """Joint origins from standard DH tables: joint i turns about z, then ``d``, ``a``, ``alpha``.

    ``Rz(θ) Tz(d)`` commute, so each ``Tz(d_i)`` joins the origin before joint i, and the ``Tx(a) Rx(alpha)``
    of joint i the origin of joint i+1; the UR's last ``a`` and ``alpha`` are zero."""
    a, d, alpha = (np.asarray(v, dtype=np.float64) for v in (a, d, alpha))
    for name, v in (("a", a), ("d", d), ("alpha", alpha)):
        if v.shape != (6,) or not np.all(np.isfinite(v)):
            raise ConfigError(f"{source}: dh.{name} must be 6 finite numbers, got {v.tolist()}")
    if a[5] != 0 or alpha[5] != 0:
        raise ConfigError(f"{source}: dh.a[5] and dh.alpha[5] must be 0 for a UR arm (tool0 is the last frame)")
    origins = [make_pose(t=(0.0, 0.0, d[0]))]
    for i in range(1, 6):
        origins.append(make_pose(t=(a[i - 1], 0.0, 0.0)) @ _rx(alpha[i - 1]) @ make_pose(t=(0.0, 0.0, d[i])))
    return URKinematics(tuple(origins), source)


UR5E = from_dh(**UR5E_DH, source="ur5e")


def _joint_origin(entry, where: str) -> np.ndarray:
    if not isinstance(entry, dict):
        raise ConfigError(f"{where}: expected a mapping of {', '.join(_ORIGIN_KEYS)}")
    unknown = sorted(set(entry) - set(_ORIGIN_KEYS))
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]} (allowed: {', '.join(_ORIGIN_KEYS)})")
    values = []
    for key in _ORIGIN_KEYS:
        v = entry.get(key, 0.0)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"{where}.{key}: expected a finite number, got {v!r}")
        values.append(float(v))
    return _origin(*values)


def load_kinematics(name_or_path: str | Path) -> URKinematics:
    """``ur5e`` (the default parameters) or a kinematics YAML file (see the module doc)."""
    if str(name_or_path) == "ur5e":
        return UR5E
    path = Path(name_or_path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"kinematics file {path}: cannot read it: {exc.strerror or exc}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"kinematics file {path}: not valid YAML: {exc}") from exc
    if not isinstance(data, dict) or not ({"kinematics", "dh"} & set(data)):
        raise ConfigError(f"kinematics file {path}: expected a 'kinematics:' mapping (per joint x, y, z, roll, "
                          f"pitch, yaw) or 'dh: {{a, d, alpha}}'")
    if "dh" in data:
        dh = data["dh"]
        if not isinstance(dh, dict) or set(dh) - {"a", "d", "alpha"} or not {"a", "d", "alpha"} <= set(dh):
            raise ConfigError(f"kinematics file {path}: dh needs exactly a, d and alpha, got {sorted(dh or {})}")
        return from_dh(dh["a"], dh["d"], dh["alpha"], source=str(path))
    joints = data["kinematics"]
    if not isinstance(joints, dict):
        raise ConfigError(f"kinematics file {path}: 'kinematics' must be a mapping")
    unknown = sorted(set(joints) - set(_YAML_JOINTS) - {"hash"})
    if unknown:
        raise ConfigError(f"kinematics file {path}: unknown joint kinematics.{unknown[0]} "
                          f"(allowed: {', '.join(_YAML_JOINTS)}, hash)")
    missing = [j for j in _YAML_JOINTS if j not in joints]
    if missing:
        raise ConfigError(f"kinematics file {path}: kinematics lacks {', '.join(missing)}")
    return URKinematics(tuple(_joint_origin(joints[j], f"{path}: kinematics.{j}") for j in _YAML_JOINTS),
                        str(path))


def joints_by_name(names, positions, wanted: tuple[str, ...] = JOINT_NAMES) -> np.ndarray | None:
    """The angles of ``wanted`` (in that order) from a JointState's names and positions; None when one is
    missing or the lists do not match."""
    if len(names) != len(positions):
        return None
    index = {str(n): i for i, n in enumerate(names)}
    try:
        return np.array([float(positions[index[w]]) for w in wanted])
    except KeyError:
        return None
