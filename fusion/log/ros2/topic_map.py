"""The topic map: which topics of a ROS 2 bag feed which vtloc input, and how to read them.

Loaded from ``configs/ros2/<name>.yaml`` (``default``: the UR ROS 2 driver, a RealSense under
``/camera/camera`` bound to the rig's depth camera, a GelSight Mini on ``/gsmini/image_raw``) or from a
YAML path; unknown keys are refused, naming the key. A topic that does not start with ``/`` is taken
relative to its binding's ``namespace``, else the map's. Where a binding lists several topics, the first
one the bag has is used (``image_raw`` or its ``/compressed`` transport). A rig camera the map does not
bind is reported as missing, not refused.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from vtloc.frontends.core import typed_config
from vtloc.fusion.log.ros2.kinematics import JOINT_NAMES

DISTROS = ("auto", "humble", "iron", "jazzy", "kilted")


@dataclass(frozen=True)
class StampConfig:
    """Where a stream's stamps come from: the message header (a zero header stamp falls back to the log
    time, as some drivers leave it empty) or the bag's log (receive) time; plus a fixed offset."""

    source: Literal["header", "log"] = "header"
    offset_ms: float = 0.0

    @property
    def offset_ns(self) -> int:
        return round(self.offset_ms * 1e6)


def _topics(value) -> tuple[str, ...]:
    return (value,) if isinstance(value, str) else tuple(value)


@dataclass(frozen=True)
class CameraBinding:
    color: str | tuple[str, ...]        # one topic, or candidates: the first the bag has is used
    depth: str | tuple[str, ...] = ()
    camera_info: str | None = None
    namespace: str = ""
    frame: str | None = None            # the optical frame, for hand_T_cam from /tf_static
    extrinsics: Literal["rig", "tf_static"] = "rig"   # rig: /tf_static only where the rig leaves it out
    depth_scale_mm: float = 1.0         # millimetres per depth unit (16UC1); 32FC1 depth is in metres
    pair_tolerance_ms: float = 15.0     # colour and depth of one frame: stamps at most this far apart
    color_stamp: StampConfig = field(default_factory=StampConfig)
    depth_stamp: StampConfig = field(default_factory=StampConfig)

    def __post_init__(self):
        object.__setattr__(self, "color", _topics(self.color))
        object.__setattr__(self, "depth", _topics(self.depth))
        if not self.color:
            raise ValueError("color: at least one topic is needed")
        if not self.depth_scale_mm > 0:
            raise ValueError(f"depth_scale_mm: must be positive, got {self.depth_scale_mm}")
        if not self.pair_tolerance_ms >= 0:
            raise ValueError(f"pair_tolerance_ms: must be non-negative, got {self.pair_tolerance_ms}")


@dataclass(frozen=True)
class GelSightBinding:
    image: str | tuple[str, ...] = ("/gsmini/image_raw",)
    namespace: str = ""
    # auto: as the message says, with "passthrough" and 8UC3 read as bgr8 (the Mini's driver publishes
    # OpenCV frames); bgr8 / rgb8: whatever the message says
    encoding: Literal["auto", "bgr8", "rgb8"] = "auto"
    stamp: StampConfig = field(default_factory=StampConfig)

    def __post_init__(self):
        object.__setattr__(self, "image", _topics(self.image))
        if not self.image:
            raise ValueError("image: at least one topic is needed")


@dataclass(frozen=True)
class KinematicsConfig:
    """The hand pose: ``tf`` (world_frame → hand_frame through /tf and /tf_static), ``tool0_controller``
    (the driver's controller-reported TCP, ``base`` → ``tool0_controller``, joined to world_frame through
    /tf_static) or ``joint_states`` (forward kinematics with ``model``: ``ur5e`` or a kinematics file)."""

    source: Literal["tf", "tool0_controller", "joint_states"] = "tf"
    tf_topic: str = "/tf"
    joint_states_topic: str = "/joint_states"
    joint_names: tuple[str, ...] = JOINT_NAMES
    model: str = "ur5e"
    max_tf_age_ms: float = 50.0         # a /tf chain whose links are further apart in time is skipped
    stamp: StampConfig = field(default_factory=StampConfig)

    def __post_init__(self):
        if len(self.joint_names) != 6 or len(set(self.joint_names)) != 6:
            raise ValueError(f"joint_names: expected 6 distinct names, got {list(self.joint_names)}")


@dataclass(frozen=True)
class TimeRange:
    """Seconds after the bag's first message; None: from the start / to the end."""

    start_s: float | None = None
    end_s: float | None = None

    def __post_init__(self):
        if self.start_s is not None and self.end_s is not None and not self.start_s < self.end_s:
            raise ValueError(f"time_range: start_s {self.start_s} must lie before end_s {self.end_s}")


@dataclass(frozen=True)
class TopicMap:
    name: str = "default"
    rig: str = "ur5e_collocated"        # rig name or YAML; intrinsics come from camera_info
    distro: Literal["auto", "humble", "iron", "jazzy", "kilted"] = "auto"   # auto: the bag's, else jazzy
    namespace: str = ""
    world_frame: str = "base_link"
    hand_frame: str = "tool0"
    tf_static_topic: str = "/tf_static"
    cameras: dict[str, CameraBinding] = field(default_factory=dict)
    gelsight: GelSightBinding | None = field(default_factory=GelSightBinding)
    kinematics: KinematicsConfig = field(default_factory=KinematicsConfig)
    time_range: TimeRange = field(default_factory=TimeRange)
    reorder_window_s: float = 0.5       # records are put in stamp order within this window

    def __post_init__(self):
        if not self.reorder_window_s >= 0:
            raise ValueError(f"reorder_window_s: must be non-negative, got {self.reorder_window_s}")

    def topic(self, name: str, namespace: str = "") -> str:
        """A topic name with its namespace applied."""
        if name.startswith("/"):
            return name
        ns = (namespace or self.namespace).strip("/")
        return f"/{ns}/{name}" if ns else f"/{name}"


def load_topic_map(name_or_path: str | Path | TopicMap | None = None) -> TopicMap:
    """A topic map by name (``configs/ros2/``), from a YAML path, or as given; None: ``default``."""
    if isinstance(name_or_path, TopicMap):
        return name_or_path
    return typed_config.load_yaml(TopicMap, typed_config.resolve_config("ros2", name_or_path or "default"))
