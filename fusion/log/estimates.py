"""Estimator output in a log: the object pose with its covariance and diagnostics, POE overlays and the
mesh at the estimate. The pose travels twice: as a ``PoseInFrame`` for Foxglove, and
exactly (JSON) with the covariance and diagnostics on ``/estimate/diagnostics``, which is what reads back.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.CircleAnnotation_pb2 import CircleAnnotation
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.Point2_pb2 import Point2
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.TriangleListPrimitive_pb2 import TriangleListPrimitive

from vtloc.frontends.core import poses
from vtloc.frontends.core.errors import LogError
from vtloc.fusion.log import topics
from vtloc.fusion.log.codec import (
    COVARIANCE_SCHEMA,
    POSE_ARRAY_SCHEMA,
    STAMP_SCHEMA,
    WORLD_FRAME,
    BadMessageError,
    Encoded,
    flat,
    json_message,
    json_schema,
    pose_in_frame,
    pose_msg,
    proto_schema,
    stamp_fields,
    stamp_msg,
)
from vtloc.fusion.log.decode import json_matrix, json_stamp, load_json_object

ESTIMATE_SCHEMA = json_schema("vtloc.Estimate", {
    **STAMP_SCHEMA, "world_T_obj": POSE_ARRAY_SCHEMA, "covariance": COVARIANCE_SCHEMA,
    "diagnostics": {"type": "object"},
})


@dataclass
class LoggedEstimate:
    """An estimate as logged by ``LogWriter.write_estimate``, read back exactly."""

    stamp_ns: int
    world_T_obj: np.ndarray
    covariance: np.ndarray                     # 6x6 in the Pose3 tangent [rotation, translation]
    diagnostics: dict[str, Any] = field(default_factory=dict)


def encode_estimate(stamp_ns: int, world_T_obj, cov6x6, diagnostics: dict | None) -> list[Encoded]:
    T = poses.check_matrix4(world_T_obj, "estimate world_T_obj")
    cov = np.asarray(cov6x6, dtype=np.float64)
    if cov.shape != (6, 6):
        raise LogError(f"estimate covariance: expected 6x6, got shape {cov.shape}")
    return [
        pose_in_frame(topics.ESTIMATE_POSE, stamp_ns, T),
        json_message(topics.ESTIMATE_DIAGNOSTICS, ESTIMATE_SCHEMA, {
            **stamp_fields(stamp_ns), "world_T_obj": flat(T), "covariance": flat(cov),
            "diagnostics": diagnostics or {}}),
    ]


def decode_estimate(data: bytes) -> LoggedEstimate:
    """An ``/estimate/diagnostics`` message back to a ``LoggedEstimate``; BadMessageError if malformed.

    Non-finite covariance entries were logged as null (strict JSON) and come back as NaN.
    """
    obj = load_json_object(data)
    diag = obj.get("diagnostics", {})
    if not isinstance(diag, dict):
        raise BadMessageError("diagnostics must be a JSON object")
    T = json_matrix(obj, "world_T_obj", (4, 4))
    if not np.all(np.isfinite(T)):
        raise BadMessageError("estimate world_T_obj is not finite")
    return LoggedEstimate(json_stamp(obj), T, json_matrix(obj, "covariance", (6, 6)), diag)


def _color(r: float, g: float, b: float, a: float = 1.0) -> Color:
    return Color(r=r, g=g, b=b, a=a)


def encode_poe(stamp_ns: int, camera_id: str, poe_px, goal_px=None) -> Encoded:
    """The POE (green) and the goal (red) as circles, joined by a line, over the camera image."""
    ts = stamp_msg(stamp_ns)
    poe = np.asarray(poe_px, dtype=np.float64).reshape(2)
    msg = ImageAnnotations(circles=[CircleAnnotation(
        timestamp=ts, position=Point2(x=poe[0], y=poe[1]), diameter=14.0, thickness=2.0,
        outline_color=_color(0.1, 0.9, 0.2), fill_color=_color(0, 0, 0, 0))])
    if goal_px is not None:
        goal = np.asarray(goal_px, dtype=np.float64).reshape(2)
        msg.circles.append(CircleAnnotation(
            timestamp=ts, position=Point2(x=goal[0], y=goal[1]), diameter=14.0, thickness=2.0,
            outline_color=_color(0.95, 0.2, 0.1), fill_color=_color(0, 0, 0, 0)))
        msg.points.append(PointsAnnotation(
            timestamp=ts, type=PointsAnnotation.LINE_LIST, thickness=1.5,
            points=[Point2(x=poe[0], y=poe[1]), Point2(x=goal[0], y=goal[1])],
            outline_color=_color(1.0, 0.8, 0.1)))
    return Encoded(topics.estimate_poe(camera_id), proto_schema(ImageAnnotations), msg.SerializeToString())


def encode_mesh(stamp_ns: int, vertices, faces, world_T_obj) -> Encoded:
    """The object mesh placed at ``world_T_obj``, as an indexed triangle list in the world frame."""
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3:
        raise LogError(f"mesh: expected Nx3 vertices and Mx3 faces, got {V.shape} and {F.shape}")
    if F.size and (F.min() < 0 or F.max() >= len(V)):
        raise LogError(f"mesh: face indices must lie in [0, {len(V)}), got [{F.min()}, {F.max()}]")
    T = poses.check_matrix4(world_T_obj, "mesh world_T_obj")
    triangles = TriangleListPrimitive(
        pose=pose_msg(T), points=[Point3(x=x, y=y, z=z) for x, y, z in V],
        color=_color(0.85, 0.85, 0.9, 0.8), indices=F.reshape(-1).tolist())
    entity = SceneEntity(timestamp=stamp_msg(stamp_ns), frame_id=WORLD_FRAME, id="object", triangles=[triangles])
    return Encoded(topics.ESTIMATE_MESH, proto_schema(SceneUpdate), SceneUpdate(entities=[entity]).SerializeToString())
