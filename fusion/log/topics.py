"""MCAP topic names of a vtloc log, and the parser that maps a topic back to its role.

Per camera ``<id>`` (the rig's camera name): ``/cam/<id>/color``, ``/cam/<id>/depth`` and
``/cam/<id>/calibration``. The GelSight named ``gelsight`` logs on ``/gelsight/image`` (and its pinhole
view on ``/gelsight/calibration``); any other sensor id ``<s>`` on ``/gelsight/<s>/image``. Ground truth
and estimates have their own prefixes, so a replay can strip them (``/truth/``, ``/estimate/``).
"""

from __future__ import annotations

import re

ROBOT_STATE = "/robot/state"                 # JSON, exact 4x4 world_T_hand + joints: the source of truth
ROBOT_POSE = "/robot/world_T_hand"           # foxglove.PoseInFrame, for viewing and foreign logs
TF = "/tf"                                   # foxglove.FrameTransforms world -> hand, for viewing
TF_STATIC = "/tf_static"                     # foxglove.FrameTransforms hand -> cameras and gel

TRUTH_STATE = "/truth/state"                 # JSON, exact GroundTruth
TRUTH_OBJ_POSE = "/truth/world_T_obj"        # foxglove.PoseInFrame, for viewing
TRUTH_HAND_POSE = "/truth/world_T_hand"      # foxglove.PoseInFrame, for viewing
TRUTH_GELSIGHT_DEPTH = "/truth/gelsight/depth_mm"   # RawImage 32FC1
TRUTH_GELSIGHT_NORMALS = "/truth/gelsight/normals"  # RawImage 32FC3
TRUTH_GELSIGHT_NORMALS_RGB = "/truth/gelsight/normals_rgb"  # RawImage rgb8, the normals for viewing
TRUTH_GELSIGHT_MASK = "/truth/gelsight/mask"        # RawImage mono8, 255 = contact

ESTIMATE_POSE = "/estimate/world_T_obj"      # foxglove.PoseInFrame
ESTIMATE_DIAGNOSTICS = "/estimate/diagnostics"  # JSON: exact pose, covariance, diagnostics
ESTIMATE_MESH = "/estimate/mesh"             # foxglove.SceneUpdate

DEFAULT_GELSIGHT_ID = "gelsight"
TRUTH_PREFIX = "/truth/"
ESTIMATE_PREFIX = "/estimate/"

_ID = r"[A-Za-z0-9_\-]+"
_ID_RE = re.compile(rf"^{_ID}$")


def _check_id(sensor_id: str, what: str) -> str:
    if not isinstance(sensor_id, str) or not _ID_RE.match(sensor_id):
        raise ValueError(f"{what} {sensor_id!r} cannot be part of a topic name (letters, digits, _ and - only)")
    return sensor_id


def camera_color(camera_id: str) -> str:
    return f"/cam/{_check_id(camera_id, 'camera id')}/color"


def camera_depth(camera_id: str) -> str:
    return f"/cam/{_check_id(camera_id, 'camera id')}/depth"


def camera_calibration(camera_id: str) -> str:
    return f"/cam/{_check_id(camera_id, 'camera id')}/calibration"


def gelsight_image(sensor_id: str = DEFAULT_GELSIGHT_ID) -> str:
    if sensor_id == DEFAULT_GELSIGHT_ID:
        return "/gelsight/image"
    return f"/gelsight/{_check_id(sensor_id, 'GelSight sensor id')}/image"


def gelsight_calibration(sensor_id: str = DEFAULT_GELSIGHT_ID) -> str:
    if sensor_id == DEFAULT_GELSIGHT_ID:
        return "/gelsight/calibration"
    return f"/gelsight/{_check_id(sensor_id, 'GelSight sensor id')}/calibration"


def estimate_poe(camera_id: str) -> str:
    return f"/estimate/poe/{_check_id(camera_id, 'camera id')}"


_PATTERNS = [
    (re.compile(rf"^/cam/({_ID})/color$"), "camera_color"),
    (re.compile(rf"^/cam/({_ID})/depth$"), "camera_depth"),
    (re.compile(rf"^/cam/({_ID})/calibration$"), "camera_calibration"),
    (re.compile(r"^/gelsight/image$"), "gelsight_image"),
    (re.compile(rf"^/gelsight/({_ID})/image$"), "gelsight_image"),
    (re.compile(r"^/gelsight/calibration$"), "gelsight_calibration"),
    (re.compile(rf"^/gelsight/({_ID})/calibration$"), "gelsight_calibration"),
    (re.compile(rf"^/estimate/poe/({_ID})$"), "estimate_poe"),
]

_FIXED = {
    ROBOT_STATE: "robot_state",
    ROBOT_POSE: "robot_pose",
    TF: "tf",
    TF_STATIC: "tf_static",
    TRUTH_STATE: "truth_state",
    TRUTH_OBJ_POSE: "truth_obj_pose",
    TRUTH_HAND_POSE: "truth_hand_pose",
    TRUTH_GELSIGHT_DEPTH: "truth_gelsight_depth",
    TRUTH_GELSIGHT_NORMALS: "truth_gelsight_normals",
    TRUTH_GELSIGHT_NORMALS_RGB: "truth_gelsight_normals_rgb",
    TRUTH_GELSIGHT_MASK: "truth_gelsight_mask",
    ESTIMATE_POSE: "estimate_pose",
    ESTIMATE_DIAGNOSTICS: "estimate_diagnostics",
    ESTIMATE_MESH: "estimate_mesh",
}


def parse(topic: str) -> tuple[str, str | None] | None:
    """``(role, sensor_id)`` for a vtloc topic, or None for a topic vtloc does not know.

    Roles are the names of the constructors above (``camera_color``, ``robot_state``, ...); sensor_id is
    the camera or GelSight id where the topic has one.
    """
    if topic in _FIXED:
        return _FIXED[topic], None
    for pattern, role in _PATTERNS:
        m = pattern.match(topic)
        if m:
            sensor = m.group(1) if m.groups() else DEFAULT_GELSIGHT_ID
            return role, sensor
    return None


def expected(rig) -> list[str]:
    """The topics a vtloc log recorded with ``rig`` should have."""
    out = [ROBOT_STATE, gelsight_image()]
    for cam in rig.cameras:
        out += [camera_color(cam.name), camera_calibration(cam.name)]
        if cam.has_depth:
            out.append(camera_depth(cam.name))
    return out
