"""vtloc records → MCAP messages with the Foxglove protobuf schemas; the schemas, and the
message types shared with decoding (``decode``).

Encoding turns one record into one or more ``Encoded`` messages (topic, schema, bytes). Exact values
(poses, joints, truth) travel as JSON, whose floats round-trip bit for bit; the protobuf poses beside
them are for viewing.

The JSON follows what Foxglove's JSON-schema parser accepts: matrices are flat row-major arrays of numbers
(it rejects arrays whose items are arrays), and a stamp is written as ``{"sec", "nsec"}``, each exact in
JavaScript, since a JSON integer of nanoseconds (about 1.8e18 today, beyond 2^53) is rounded there.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from typing import NamedTuple

import cv2
import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp
from mcap_protobuf.schema import build_file_descriptor_set

from vtloc.frontends.core import poses
from vtloc.frontends.core.errors import LogError
from vtloc.frontends.core.records import CameraFrame, GelSightFrame, GelSightTruth, GroundTruth, RobotState
from vtloc.frontends.core.rig import CameraConfig, RigConfig
from vtloc.fusion.eval.report import to_jsonable
from vtloc.fusion.log import topics

WORLD_FRAME = "world"
HAND_FRAME = "hand"
GEL_FRAME = "gel"


class BadMessageError(LogError):
    """One message cannot be decoded (wrong size, undecodable image, bad JSON); the reader skips it."""


@dataclass(frozen=True)
class SchemaDef:
    name: str
    encoding: str            # MCAP schema encoding: "protobuf" or "jsonschema"
    data: bytes
    message_encoding: str    # "protobuf" or "json"


class Encoded(NamedTuple):
    topic: str
    schema: SchemaDef
    data: bytes


# ---------------------------------------------------------------- schemas

PROTO_CLASSES = {
    cls.DESCRIPTOR.full_name: cls
    for cls in (CameraCalibration, CompressedImage, RawImage, PoseInFrame, FrameTransforms,
                ImageAnnotations, SceneUpdate)
}


@cache
def proto_schema(cls) -> SchemaDef:
    fds = build_file_descriptor_set(cls)
    return SchemaDef(cls.DESCRIPTOR.full_name, "protobuf", fds.SerializeToString(), "protobuf")


def matrix_schema(rows: int, cols: int) -> dict:
    """A rows×cols matrix as a flat row-major array of numbers."""
    n = rows * cols
    return {"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n,
            "description": f"{rows}x{cols} matrix, row-major"}


POSE_ARRAY_SCHEMA = matrix_schema(4, 4)
COVARIANCE_SCHEMA = matrix_schema(6, 6)
STAMP_SCHEMA = {
    "stamp": {"type": "object", "description": "the exact stamp: sec * 1e9 + nsec nanoseconds",
              "properties": {"sec": {"type": "integer", "minimum": 0},
                             "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}},
}


def json_schema(name: str, properties: dict) -> SchemaDef:
    body = {"title": name, "type": "object", "properties": properties}
    return SchemaDef(name, "jsonschema", json.dumps(body).encode(), "json")


ROBOT_STATE_SCHEMA = json_schema("vtloc.RobotState", {
    **STAMP_SCHEMA, "world_T_hand": POSE_ARRAY_SCHEMA,
    "joints_rad": {"type": "array", "items": {"type": "number"}, "minItems": 6, "maxItems": 6},
})
TRUTH_SCHEMA = json_schema("vtloc.GroundTruth", {
    **STAMP_SCHEMA, "world_T_obj": POSE_ARRAY_SCHEMA, "world_T_hand": POSE_ARRAY_SCHEMA,
    "in_contact": {"type": "boolean"},
})


def stamp_fields(stamp_ns: int) -> dict:
    """A stamp as the JSON messages carry it: ``{"stamp": {"sec", "nsec"}}``."""
    ns = int(stamp_ns)
    return {"stamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}}


def flat(matrix) -> list[float]:
    """A matrix as the flat row-major list the JSON messages carry."""
    return np.asarray(matrix, dtype=np.float64).reshape(-1).tolist()


# ---------------------------------------------------------------- encoding helpers

def stamp_msg(stamp_ns: int) -> Timestamp:
    return Timestamp(seconds=int(stamp_ns) // 1_000_000_000, nanos=int(stamp_ns) % 1_000_000_000)


def pose_msg(T: np.ndarray) -> Pose:
    w, x, y, z = poses.to_quat_wxyz(T)
    t = T[:3, 3]
    return Pose(position=Vector3(x=t[0], y=t[1], z=t[2]), orientation=Quaternion(x=x, y=y, z=z, w=w))


def pose_in_frame(topic: str, stamp_ns: int, T: np.ndarray, frame_id: str = WORLD_FRAME) -> Encoded:
    msg = PoseInFrame(timestamp=stamp_msg(stamp_ns), frame_id=frame_id, pose=pose_msg(T))
    return Encoded(topic, proto_schema(PoseInFrame), msg.SerializeToString())


def _transform(stamp_ns: int, parent: str, child: str, T: np.ndarray) -> FrameTransform:
    w, x, y, z = poses.to_quat_wxyz(T)
    t = T[:3, 3]
    return FrameTransform(timestamp=stamp_msg(stamp_ns), parent_frame_id=parent, child_frame_id=child,
                          translation=Vector3(x=t[0], y=t[1], z=t[2]),
                          rotation=Quaternion(x=x, y=y, z=z, w=w))


def json_message(topic: str, schema: SchemaDef, obj: dict) -> Encoded:
    return Encoded(topic, schema, json.dumps(to_jsonable(obj), allow_nan=False).encode())


def _raw_image(topic: str, stamp_ns: int, frame_id: str, arr: np.ndarray, encoding: str) -> Encoded:
    arr = np.ascontiguousarray(arr)
    h, w = arr.shape[:2]
    msg = RawImage(timestamp=stamp_msg(stamp_ns), frame_id=frame_id, width=w, height=h, encoding=encoding,
                   step=arr.strides[0], data=arr.astype(arr.dtype.newbyteorder("<"), copy=False).tobytes())
    return Encoded(topic, proto_schema(RawImage), msg.SerializeToString())


def gel_frame_id(sensor_id: str) -> str:
    return GEL_FRAME if sensor_id == topics.DEFAULT_GELSIGHT_ID else sensor_id


# ---------------------------------------------------------------- encoding records

def encode_record(record, color_encoding: str = "jpeg", jpeg_quality: int = 95) -> list[Encoded]:
    """The messages that carry one record. ``color_encoding`` is ``"jpeg"``, ``"raw"`` (lossless) or
    ``"keep"`` (a frame still compressed keeps its JPEG or PNG bytes, any other is written raw).

    GelSight truth maps are stored as float32 (their documented type), so float32 input round-trips exactly.
    """
    if isinstance(record, CameraFrame):
        return _encode_camera(record, color_encoding, jpeg_quality)
    if isinstance(record, GelSightFrame):
        return [_raw_image(topics.gelsight_image(record.sensor_id), record.stamp_ns,
                           gel_frame_id(record.sensor_id), record.image, "rgb8")]
    if isinstance(record, RobotState):
        T = record.world_T_hand
        tf = FrameTransforms(transforms=[_transform(record.stamp_ns, WORLD_FRAME, HAND_FRAME, T)])
        return [
            json_message(topics.ROBOT_STATE, ROBOT_STATE_SCHEMA, {
                **stamp_fields(record.stamp_ns), "world_T_hand": flat(T), "joints_rad": record.joints_rad}),
            pose_in_frame(topics.ROBOT_POSE, record.stamp_ns, T),
            Encoded(topics.TF, proto_schema(FrameTransforms), tf.SerializeToString()),
        ]
    if isinstance(record, GroundTruth):
        return [
            json_message(topics.TRUTH_STATE, TRUTH_SCHEMA, {
                **stamp_fields(record.stamp_ns), "world_T_obj": flat(record.world_T_obj),
                "world_T_hand": flat(record.world_T_hand), "in_contact": record.in_contact}),
            pose_in_frame(topics.TRUTH_OBJ_POSE, record.stamp_ns, record.world_T_obj),
            pose_in_frame(topics.TRUTH_HAND_POSE, record.stamp_ns, record.world_T_hand),
        ]
    if isinstance(record, GelSightTruth):
        mask = np.where(np.asarray(record.mask, dtype=bool), 255, 0).astype(np.uint8)
        normals = np.asarray(record.normals, dtype=np.float32)
        return [
            _raw_image(topics.TRUTH_GELSIGHT_DEPTH, record.stamp_ns, GEL_FRAME,
                       np.asarray(record.depth_mm, dtype=np.float32), "32FC1"),
            _raw_image(topics.TRUTH_GELSIGHT_NORMALS, record.stamp_ns, GEL_FRAME, normals, "32FC3"),
            # Foxglove's image panel cannot show 32FC3: the usual normal-map colours beside the exact data
            _raw_image(topics.TRUTH_GELSIGHT_NORMALS_RGB, record.stamp_ns, GEL_FRAME, normals_rgb(normals), "rgb8"),
            _raw_image(topics.TRUTH_GELSIGHT_MASK, record.stamp_ns, GEL_FRAME, mask, "mono8"),
        ]
    raise LogError(f"cannot log a record of type {type(record).__name__}")


def normals_rgb(normals: np.ndarray) -> np.ndarray:
    """Unit normals as rgb8, each component mapped from [-1, 1] to [0, 255] (flat gel: (128, 128, 255))."""
    n = np.nan_to_num(np.asarray(normals, dtype=np.float32), nan=0.0)
    return np.clip(np.rint((n + 1.0) * 127.5), 0, 255).astype(np.uint8)


def _encode_camera(frame: CameraFrame, color_encoding: str, jpeg_quality: int) -> list[Encoded]:
    out = []
    if color_encoding == "keep" and frame.compressed is not None:
        data = frame.compressed
        msg = CompressedImage(timestamp=stamp_msg(frame.stamp_ns), frame_id=frame.camera_id, data=data,
                              format="png" if data[:4] == b"\x89PNG" else "jpeg")
        out.append(Encoded(topics.camera_color(frame.camera_id), proto_schema(CompressedImage),
                           msg.SerializeToString()))
    elif color_encoding == "jpeg":
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR),
                               [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        if not ok:
            raise LogError(f"camera {frame.camera_id}: JPEG encoding failed at stamp {frame.stamp_ns}")
        msg = CompressedImage(timestamp=stamp_msg(frame.stamp_ns), frame_id=frame.camera_id,
                              data=buf.tobytes(), format="jpeg")
        out.append(Encoded(topics.camera_color(frame.camera_id), proto_schema(CompressedImage),
                           msg.SerializeToString()))
    elif color_encoding in ("raw", "keep"):
        out.append(_raw_image(topics.camera_color(frame.camera_id), frame.stamp_ns, frame.camera_id,
                              frame.rgb, "rgb8"))
    else:
        raise LogError(f"color_encoding must be 'jpeg', 'raw' or 'keep', got {color_encoding!r}")
    if frame.depth_mm is not None:
        out.append(_raw_image(topics.camera_depth(frame.camera_id), frame.stamp_ns, frame.camera_id,
                              frame.depth_mm, "16UC1"))
    return out


def encode_calibration(camera: CameraConfig, stamp_ns: int) -> Encoded:
    fx, fy, cx, cy = camera.fx, camera.fy, camera.cx, camera.cy
    model = "rational_polynomial" if len(camera.distortion) == 8 else "plumb_bob"
    msg = CameraCalibration(
        timestamp=stamp_msg(stamp_ns), frame_id=camera.name, width=camera.width, height=camera.height,
        distortion_model=model, D=list(camera.distortion), K=[fx, 0, cx, 0, fy, cy, 0, 0, 1],
        R=[1, 0, 0, 0, 1, 0, 0, 0, 1], P=[fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0])
    return Encoded(topics.camera_calibration(camera.name), proto_schema(CameraCalibration),
                   msg.SerializeToString())


def encode_gel_calibration(rig: RigConfig, stamp_ns: int) -> Encoded:
    """The GelSight image as a pinhole camera in the ``gel`` frame, so Foxglove can place it in 3D.

    The tactile image is treated as orthographic (``pixmm`` per pixel); the pinhole with the focal length
    ``gel_distance_mm / pixmm`` has that scale exactly at the gel surface, ``gel_distance_mm`` ahead.
    """
    gs = rig.gelsight
    f = gs.gel_distance_mm / gs.pixmm
    cx, cy = (gs.width - 1) / 2.0, (gs.height - 1) / 2.0
    msg = CameraCalibration(
        timestamp=stamp_msg(stamp_ns), frame_id=GEL_FRAME, width=gs.width, height=gs.height,
        distortion_model="plumb_bob", D=[0.0] * 5, K=[f, 0, cx, 0, f, cy, 0, 0, 1],
        R=[1, 0, 0, 0, 1, 0, 0, 0, 1], P=[f, 0, cx, 0, 0, f, cy, 0, 0, 0, 1, 0])
    return Encoded(topics.gelsight_calibration(), proto_schema(CameraCalibration), msg.SerializeToString())


def display_hints(rig: RigConfig) -> dict[str, str]:
    """The ``display`` metadata: per depth topic, the value range to set in Foxglove's image panel.

    A 16UC1 depth image in mm shown over the full 0..65535 range looks black; the rig's valid depth
    range is the range worth showing."""
    hints = {}
    for cam in rig.cameras:
        if cam.has_depth:
            hints[topics.camera_depth(cam.name)] = json.dumps({
                "encoding": "16UC1", "unit": "mm", "invalid": 0, "min_value": round(1e3 * cam.depth_min_range_m),
                "max_value": round(1e3 * cam.depth_max_range_m)})
    return hints


def encode_static_transforms(rig: RigConfig, stamp_ns: int) -> Encoded:
    transforms = [_transform(stamp_ns, HAND_FRAME, cam.name, cam.hand_T_cam.matrix()) for cam in rig.cameras]
    transforms.append(_transform(stamp_ns, HAND_FRAME, GEL_FRAME, rig.hand_T_gel_matrix()))
    msg = FrameTransforms(transforms=transforms)
    return Encoded(topics.TF_STATIC, proto_schema(FrameTransforms), msg.SerializeToString())
