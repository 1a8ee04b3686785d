"""MCAP messages → vtloc records, the reverse of ``codec``.

Decoding turns one message back into a record, or into a *part* of one (a camera's color and depth travel
on two topics; GelSight truth on three), which the reader assembles. Every failure is a
``BadMessageError`` naming what was wrong, so the reader can skip the message and count it.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass

import numpy as np
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

from vtloc.frontends.core import poses
from vtloc.frontends.core.errors import InputError
from vtloc.frontends.core.records import (
    CameraFrame,
    EncodedRGB,
    GelSightFrame,
    GelSightTruth,
    GroundTruth,
    RobotState,
    decode_compressed_rgb,
)
from vtloc.fusion.log import topics
from vtloc.fusion.log.codec import PROTO_CLASSES, BadMessageError


@dataclass
class ImagePart:
    """One topic's share of a record that spans several topics."""

    role: str                 # the topic role (topics.parse)
    sensor_id: str | None
    stamp_ns: int
    array: np.ndarray | EncodedRGB     # a camera's color may arrive still encoded


def _parse_proto(schema_name: str, data: bytes, expected: tuple[str, ...]):
    if schema_name not in expected:
        raise BadMessageError(f"schema {schema_name!r} where {' or '.join(expected)} was expected")
    try:
        msg = PROTO_CLASSES[schema_name]()
        msg.ParseFromString(data)
    except Exception as exc:  # protobuf raises DecodeError, and others on garbage
        raise BadMessageError(f"undecodable {schema_name}: {exc}") from exc
    return msg


# Stamps are host-clock (or sim-clock) nanoseconds: anything past 2^62 ns (the year 2116) or negative is
# damage, and would overflow the int64 arithmetic downstream.
MAX_PLAUSIBLE_STAMP_NS = 1 << 62


def plausible_stamp(ns: int, what: str = "stamp") -> int:
    """``ns``, or ``BadMessageError`` when it lies outside [0, 2^62) ns."""
    if not 0 <= ns < MAX_PLAUSIBLE_STAMP_NS:
        raise BadMessageError(f"{what} {ns} ns lies outside the plausible range [0, 2^62) ns")
    return int(ns)


def _stamp_ns(msg, log_time: int) -> int:
    """The message's own stamp; foreign recorders that leave it empty fall back to the log time."""
    if msg.HasField("timestamp"):
        ns = msg.timestamp.seconds * 1_000_000_000 + msg.timestamp.nanos
        if ns > 0:
            return plausible_stamp(ns, "timestamp")
    return plausible_stamp(int(log_time), "log time")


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


def claimed_size(buf: bytes) -> tuple[int, int] | None:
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


def _decode_color(schema_name: str, data: bytes, log_time: int, *, defer: bool = False,
                  what: str = "image") -> tuple[int, np.ndarray | EncodedRGB]:
    """(stamp, RGB pixels). With ``defer``, a compressed image whose header states its size comes back as
    an ``EncodedRGB``, decoded when first used (most replayed frames never are)."""
    msg = _parse_proto(schema_name, data, ("foxglove.CompressedImage", "foxglove.RawImage"))
    stamp = _stamp_ns(msg, log_time)
    if schema_name == "foxglove.RawImage":
        if msg.encoding not in ("rgb8", "bgr8", "8UC3"):
            raise BadMessageError(f"color image has encoding {msg.encoding!r}, not rgb8 or bgr8")
        return stamp, raw_image_array(msg)
    size = claimed_size(msg.data)
    if size is not None and (size[0] * size[1] > MAX_IMAGE_PIXELS or min(size) == 0):
        raise BadMessageError(f"compressed image header claims {size[1]}x{size[0]} pixels")
    if defer and size is not None:
        return stamp, EncodedRGB(msg.data, size, f"{what} at {stamp}")
    rgb = decode_compressed_rgb(msg.data)
    if rgb is None:
        raise BadMessageError(f"undecodable {msg.format or 'compressed'} image ({len(msg.data)} bytes)")
    return stamp, rgb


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
    """The exact stamp: ``stamp`` as ``{"sec", "nsec"}``, or ``stamp_ns`` (integer nanoseconds, as older
    logs wrote it, or its decimal digits)."""
    stamp = obj.get("stamp_ns")
    if stamp is None and isinstance(obj.get("stamp"), dict):
        sec, nsec = obj["stamp"].get("sec"), obj["stamp"].get("nsec")
        if all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in (sec, nsec)) and nsec < 10 ** 9:
            return sec * 1_000_000_000 + nsec
        raise BadMessageError(f"stamp must hold non-negative integers sec and nsec, got {obj['stamp']!r}")
    if isinstance(stamp, str) and stamp.isascii() and stamp.isdigit():
        return int(stamp)
    if stamp is None:
        raise BadMessageError(f"JSON message lacks 'stamp_ns' (has {sorted(obj)})")
    if isinstance(stamp, bool) or not isinstance(stamp, int):
        raise BadMessageError(f"stamp_ns must be an integer or its decimal digits, got {stamp!r}")
    return plausible_stamp(stamp, "stamp_ns")


def json_matrix(obj: dict, key: str, shape: tuple[int, ...]) -> np.ndarray:
    """A matrix from its flat row-major list (or, as older logs wrote it, nested lists)."""
    try:
        arr = np.asarray(json_field(obj, key), dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise BadMessageError(f"{key}: not a numeric array") from exc
    if arr.ndim == 1 and len(shape) > 1 and arr.size == int(np.prod(shape)):
        arr = arr.reshape(shape)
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
    decoded by ``estimates``).

    Raises ``BadMessageError`` for a message that cannot be decoded, including records whose own checks
    fail (``InputError`` from ``frontends.records``).
    """
    try:
        if role == "camera_color":
            stamp, rgb = _decode_color(schema_name, data, log_time, defer=True, what=f"camera {sensor_id} color")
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

