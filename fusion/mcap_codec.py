"""vtloc records ↔ MCAP messages with the Foxglove protobuf schemas (DESIGN §8.2).

Encoding turns one record into one or more ``Encoded`` messages (topic, schema, bytes). Decoding turns
one message back into a record, or into a *part* of one (a camera's color and depth travel on two
topics; GelSight truth on three), which the reader assembles. Exact values (poses, joints, truth) travel
as JSON, whose floats round-trip bit for bit; the protobuf poses beside them are for viewing.
"""

from __future__ import annotations

import json
import struct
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

from vtloc.frontends import poses
from vtloc.frontends.errors import InputError, LogError
from vtloc.frontends.records import CameraFrame, GelSightFrame, GelSightTruth, GroundTruth, RobotState
from vtloc.frontends.rig import CameraConfig, RigConfig

from . import topics
from .report_io import to_jsonable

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

_PROTO_CLASSES = {
    cls.DESCRIPTOR.full_name: cls
    for cls in (CameraCalibration, CompressedImage, RawImage, PoseInFrame, FrameTransforms,
                ImageAnnotations, SceneUpdate)
}


@cache
def proto_schema(cls) -> SchemaDef:
    fds = build_file_descriptor_set(cls)
    return SchemaDef(cls.DESCRIPTOR.full_name, "protobuf", fds.SerializeToString(), "protobuf")


POSE_ARRAY_SCHEMA = {"type": "array", "items": {"type": "array", "items": {"type": "number"}}}


def json_schema(name: str, properties: dict) -> SchemaDef:
    body = {"title": name, "type": "object", "properties": properties}
    return SchemaDef(name, "jsonschema", json.dumps(body).encode(), "json")


ROBOT_STATE_SCHEMA = json_schema("vtloc.RobotState", {
    "stamp_ns": {"type": "integer"}, "world_T_hand": POSE_ARRAY_SCHEMA,
    "joints_rad": {"type": "array", "items": {"type": "number"}},
})
TRUTH_SCHEMA = json_schema("vtloc.GroundTruth", {
    "stamp_ns": {"type": "integer"}, "world_T_obj": POSE_ARRAY_SCHEMA, "world_T_hand": POSE_ARRAY_SCHEMA,
    "in_contact": {"type": "boolean"},
})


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
    """The messages that carry one record. ``color_encoding`` is ``"jpeg"`` or ``"raw"`` (lossless).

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
                "stamp_ns": record.stamp_ns, "world_T_hand": T, "joints_rad": record.joints_rad}),
            pose_in_frame(topics.ROBOT_POSE, record.stamp_ns, T),
            Encoded(topics.TF, proto_schema(FrameTransforms), tf.SerializeToString()),
        ]
    if isinstance(record, GroundTruth):
        return [
            json_message(topics.TRUTH_STATE, TRUTH_SCHEMA, {
                "stamp_ns": record.stamp_ns, "world_T_obj": record.world_T_obj,
                "world_T_hand": record.world_T_hand, "in_contact": record.in_contact}),
            pose_in_frame(topics.TRUTH_OBJ_POSE, record.stamp_ns, record.world_T_obj),
            pose_in_frame(topics.TRUTH_HAND_POSE, record.stamp_ns, record.world_T_hand),
        ]
    if isinstance(record, GelSightTruth):
        mask = np.where(np.asarray(record.mask, dtype=bool), 255, 0).astype(np.uint8)
        return [
            _raw_image(topics.TRUTH_GELSIGHT_DEPTH, record.stamp_ns, GEL_FRAME,
                       np.asarray(record.depth_mm, dtype=np.float32), "32FC1"),
            _raw_image(topics.TRUTH_GELSIGHT_NORMALS, record.stamp_ns, GEL_FRAME,
                       np.asarray(record.normals, dtype=np.float32), "32FC3"),
            _raw_image(topics.TRUTH_GELSIGHT_MASK, record.stamp_ns, GEL_FRAME, mask, "mono8"),
        ]
    raise LogError(f"cannot log a record of type {type(record).__name__}")


def _encode_camera(frame: CameraFrame, color_encoding: str, jpeg_quality: int) -> list[Encoded]:
    out = []
    if color_encoding == "jpeg":
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR),
                               [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        if not ok:
            raise LogError(f"camera {frame.camera_id}: JPEG encoding failed at stamp {frame.stamp_ns}")
        msg = CompressedImage(timestamp=stamp_msg(frame.stamp_ns), frame_id=frame.camera_id,
                              data=buf.tobytes(), format="jpeg")
        out.append(Encoded(topics.camera_color(frame.camera_id), proto_schema(CompressedImage),
                           msg.SerializeToString()))
    elif color_encoding == "raw":
        out.append(_raw_image(topics.camera_color(frame.camera_id), frame.stamp_ns, frame.camera_id,
                              frame.rgb, "rgb8"))
    else:
        raise LogError(f"color_encoding must be 'jpeg' or 'raw', got {color_encoding!r}")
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


def encode_static_transforms(rig: RigConfig, stamp_ns: int) -> Encoded:
    transforms = [_transform(stamp_ns, HAND_FRAME, cam.name, cam.hand_T_cam.matrix()) for cam in rig.cameras]
    transforms.append(_transform(stamp_ns, HAND_FRAME, GEL_FRAME, rig.gelsight.hand_T_gel.matrix()))
    msg = FrameTransforms(transforms=transforms)
    return Encoded(topics.TF_STATIC, proto_schema(FrameTransforms), msg.SerializeToString())


# ---------------------------------------------------------------- decoding

@dataclass
class ImagePart:
    """One topic's share of a record that spans several topics."""

    role: str                 # the topic role (topics.parse)
    sensor_id: str | None
    stamp_ns: int
    array: np.ndarray


def _parse_proto(schema_name: str, data: bytes, expected: tuple[str, ...]):
    if schema_name not in expected:
        raise BadMessageError(f"schema {schema_name!r} where {' or '.join(expected)} was expected")
    try:
        msg = _PROTO_CLASSES[schema_name]()
        msg.ParseFromString(data)
    except Exception as exc:  # protobuf raises DecodeError, and others on garbage
        raise BadMessageError(f"undecodable {schema_name}: {exc}") from exc
    return msg


def _stamp_ns(msg, log_time: int) -> int:
    """The message's own stamp; foreign recorders that leave it empty fall back to the log time."""
    if msg.HasField("timestamp"):
        ns = msg.timestamp.seconds * 1_000_000_000 + msg.timestamp.nanos
        if ns > 0:
            return ns
    return int(log_time)


_RAW_ENCODINGS = {  # encoding -> (dtype, channels)
    "rgb8": (np.uint8, 3), "bgr8": (np.uint8, 3), "mono8": (np.uint8, 1), "8UC1": (np.uint8, 1),
    "8UC3": (np.uint8, 3), "16UC1": (np.dtype("<u2"), 1), "mono16": (np.dtype("<u2"), 1),
    "32FC1": (np.dtype("<f4"), 1), "32FC3": (np.dtype("<f4"), 3),
}


def raw_image_array(msg: RawImage) -> np.ndarray:
    """A RawImage's pixels as HxW or HxWxC, honouring row padding; BadMessageError on a size mismatch."""
    if msg.encoding not in _RAW_ENCODINGS:
        raise BadMessageError(f"unsupported RawImage encoding {msg.encoding!r}")
    dtype, channels = _RAW_ENCODINGS[msg.encoding]
    dtype = np.dtype(dtype)
    w, h = int(msg.width), int(msg.height)
    row_bytes = w * channels * dtype.itemsize
    step = int(msg.step) or row_bytes
    if w <= 0 or h <= 0 or step < row_bytes or len(msg.data) < step * h:
        raise BadMessageError(
            f"RawImage {w}x{h} {msg.encoding} step {msg.step} does not fit its {len(msg.data)} bytes")
    rows = np.frombuffer(msg.data, dtype=np.uint8, count=step * h).reshape(h, step)[:, :row_bytes]
    arr = np.ascontiguousarray(rows).view(dtype).reshape((h, w, channels) if channels > 1 else (h, w))
    if msg.encoding == "bgr8":
        arr = arr[:, :, ::-1]
    return np.ascontiguousarray(arr.astype(dtype.newbyteorder("="), copy=False))


MAX_IMAGE_PIXELS = 64_000_000    # a compressed image claiming more is treated as corrupt, not decoded


def _claimed_size(buf: bytes) -> tuple[int, int] | None:
    """(height, width) from a JPEG's SOF or a PNG's IHDR header, or None when it cannot tell.

    Checked before decoding so that a damaged header cannot make the decoder allocate gigabytes.
    """
    if buf[:8] == b"\x89PNG\r\n\x1a\n" and len(buf) >= 24:
        w, h = struct.unpack(">II", buf[16:24])
        return h, w
    if buf[:2] != b"\xff\xd8":
        return None
    pos = 2
    while pos + 4 <= len(buf):
        if buf[pos] != 0xFF:
            return None
        marker = buf[pos + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:   # markers without a length
            pos += 2
            continue
        (length,) = struct.unpack(">H", buf[pos + 2:pos + 4])
        if marker in (0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF):
            if pos + 9 > len(buf):
                return None
            h, w = struct.unpack(">HH", buf[pos + 5:pos + 9])
            return h, w
        pos += 2 + length
    return None


def _decode_color(schema_name: str, data: bytes, log_time: int) -> tuple[int, np.ndarray]:
    msg = _parse_proto(schema_name, data, ("foxglove.CompressedImage", "foxglove.RawImage"))
    stamp = _stamp_ns(msg, log_time)
    if schema_name == "foxglove.RawImage":
        if msg.encoding not in ("rgb8", "bgr8", "8UC3"):
            raise BadMessageError(f"color image has encoding {msg.encoding!r}, not rgb8 or bgr8")
        return stamp, raw_image_array(msg)
    size = _claimed_size(msg.data)
    if size is not None and (size[0] * size[1] > MAX_IMAGE_PIXELS or min(size) == 0):
        raise BadMessageError(f"compressed image header claims {size[1]}x{size[0]} pixels")
    buf = np.frombuffer(msg.data, dtype=np.uint8)
    bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR) if buf.size else None
    if bgr is None:
        raise BadMessageError(f"undecodable {msg.format or 'compressed'} image ({buf.size} bytes)")
    return stamp, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def load_json_object(data: bytes) -> dict:
    try:
        obj = json.loads(data)
    except (ValueError, UnicodeDecodeError, RecursionError) as exc:
        raise BadMessageError(f"invalid JSON message: {exc}") from exc
    if not isinstance(obj, dict):
        raise BadMessageError(f"JSON message is a {type(obj).__name__}, not an object")
    return obj


def json_field(obj: dict, key: str):
    if key not in obj:
        raise BadMessageError(f"JSON message lacks {key!r} (has {sorted(obj)})")
    return obj[key]


def json_stamp(obj: dict) -> int:
    stamp = json_field(obj, "stamp_ns")
    if isinstance(stamp, bool) or not isinstance(stamp, int):
        raise BadMessageError(f"stamp_ns must be an integer, got {stamp!r}")
    return stamp


def json_matrix(obj: dict, key: str, shape: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.asarray(json_field(obj, key), dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise BadMessageError(f"{key}: not a numeric array") from exc
    if arr.shape != shape:
        raise BadMessageError(f"{key}: expected shape {shape}, got {arr.shape}")
    return arr


def _pose_from_msg(msg: PoseInFrame) -> np.ndarray:
    p, q = msg.pose.position, msg.pose.orientation
    try:
        return poses.from_quat_wxyz([q.w, q.x, q.y, q.z], [p.x, p.y, p.z])
    except ValueError as exc:
        raise BadMessageError(f"PoseInFrame: {exc}") from exc


def decode(role: str, sensor_id: str | None, schema_name: str, data: bytes, log_time: int):
    """One message → a record, an ``ImagePart``, or None for roles that are not records (estimates are
    decoded by ``mcap_estimates``).

    Raises ``BadMessageError`` for a message that cannot be decoded, including records whose own checks
    fail (``InputError`` from ``frontends.records``).
    """
    try:
        if role == "camera_color":
            stamp, rgb = _decode_color(schema_name, data, log_time)
            return ImagePart(role, sensor_id, stamp, rgb)
        if role in ("camera_depth", "truth_gelsight_depth", "truth_gelsight_normals", "truth_gelsight_mask"):
            msg = _parse_proto(schema_name, data, ("foxglove.RawImage",))
            wanted = {"camera_depth": ("16UC1", "mono16"), "truth_gelsight_depth": ("32FC1",),
                      "truth_gelsight_normals": ("32FC3",), "truth_gelsight_mask": ("mono8", "8UC1")}[role]
            if msg.encoding not in wanted:
                raise BadMessageError(f"{role}: encoding {msg.encoding!r}, expected {' or '.join(wanted)}")
            return ImagePart(role, sensor_id, _stamp_ns(msg, log_time), raw_image_array(msg))
        if role == "gelsight_image":
            msg = _parse_proto(schema_name, data, ("foxglove.RawImage", "foxglove.CompressedImage"))
            if schema_name == "foxglove.CompressedImage":
                stamp, rgb = _decode_color(schema_name, data, log_time)
            else:
                if msg.encoding not in ("rgb8", "bgr8", "8UC3"):
                    raise BadMessageError(f"GelSight image has encoding {msg.encoding!r}, not rgb8 or bgr8")
                stamp, rgb = _stamp_ns(msg, log_time), raw_image_array(msg)
            return GelSightFrame(stamp, rgb, sensor_id=sensor_id or topics.DEFAULT_GELSIGHT_ID)
        if role == "robot_state":
            obj = load_json_object(data)
            return RobotState(json_stamp(obj), json_matrix(obj, "world_T_hand", (4, 4)),
                              json_matrix(obj, "joints_rad", (6,)))
        if role == "robot_pose":
            msg = _parse_proto(schema_name, data, ("foxglove.PoseInFrame",))
            return RobotState(_stamp_ns(msg, log_time), _pose_from_msg(msg))
        if role == "truth_state":
            obj = load_json_object(data)
            contact = obj.get("in_contact", False)
            if not isinstance(contact, bool):
                raise BadMessageError(f"in_contact must be true or false, got {contact!r}")
            return GroundTruth(json_stamp(obj), json_matrix(obj, "world_T_obj", (4, 4)),
                               json_matrix(obj, "world_T_hand", (4, 4)), contact)
    except InputError as exc:
        raise BadMessageError(str(exc)) from exc
    return None


def assemble_camera(color: ImagePart | None, depth: ImagePart | None) -> CameraFrame:
    if color is None:
        raise BadMessageError(f"depth for camera {depth.sensor_id} at {depth.stamp_ns} has no color image")
    try:
        return CameraFrame(color.stamp_ns, color.sensor_id, color.array,
                           None if depth is None else depth.array)
    except InputError as exc:
        raise BadMessageError(str(exc)) from exc


def assemble_gelsight_truth(parts: dict[str, ImagePart], stamp_ns: int) -> GelSightTruth:
    missing = [r for r in ("truth_gelsight_depth", "truth_gelsight_normals", "truth_gelsight_mask")
               if r not in parts]
    if missing:
        raise BadMessageError(f"GelSight truth at {stamp_ns} lacks {', '.join(missing)}")
    try:
        return GelSightTruth(stamp_ns, parts["truth_gelsight_depth"].array,
                             parts["truth_gelsight_normals"].array, parts["truth_gelsight_mask"].array != 0)
    except InputError as exc:
        raise BadMessageError(str(exc)) from exc

