"""ROS 2 messages (as rosbags deserializes them) ↔ vtloc's arrays: the one place that knows ROS's
conventions. Quaternions are xyzw in ROS and wxyz in vtloc; images may be BGR, padded, big-endian or
compressed; depth is 16UC1 in some unit, 32FC1 in metres, or behind ``compressedDepth``'s header.

Every failure is a ``BadMessageError`` naming what was wrong, so the reader skips and counts the message.
"""

from __future__ import annotations

import struct

import cv2
import numpy as np

from vtloc.frontends.core.poses import from_quat_wxyz, to_quat_wxyz
from vtloc.frontends.core.records import EncodedRGB
from vtloc.fusion.log.codec import BadMessageError
from vtloc.fusion.log.decode import MAX_IMAGE_PIXELS, claimed_size

_PNG = b"\x89PNG\r\n\x1a\n"
_IMAGE_ENCODINGS = {  # encoding -> (dtype, channels)
    "rgb8": (np.uint8, 3), "bgr8": (np.uint8, 3), "rgba8": (np.uint8, 4), "bgra8": (np.uint8, 4),
    "mono8": (np.uint8, 1), "8UC1": (np.uint8, 1), "8UC3": (np.uint8, 3), "8UC4": (np.uint8, 4),
    "mono16": (np.uint16, 1), "16UC1": (np.uint16, 1), "32FC1": (np.float32, 1),
}


def stamp_ns(header) -> int:
    """A std_msgs/Header's stamp in integer nanoseconds."""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def header_stamp(sec: int, nanosec: int, typestore) -> object:
    return typestore.types["builtin_interfaces/msg/Time"](sec=int(sec), nanosec=int(nanosec))


def split_ns(ns: int) -> tuple[int, int]:
    return int(ns) // 1_000_000_000, int(ns) % 1_000_000_000


# ------------------------------------------------------------------ poses (ROS xyzw <-> vtloc wxyz)

def matrix_from_transform(translation, rotation) -> np.ndarray:
    """geometry_msgs Vector3 + Quaternion (xyzw) → 4×4."""
    try:
        return from_quat_wxyz([rotation.w, rotation.x, rotation.y, rotation.z],
                              [translation.x, translation.y, translation.z])
    except ValueError as exc:
        raise BadMessageError(f"transform: {exc}") from exc


def xyz_xyzw(T: np.ndarray) -> tuple[list[float], list[float]]:
    """4×4 → (translation, quaternion xyzw) for a geometry_msgs Pose or Transform."""
    w, x, y, z = to_quat_wxyz(T)
    return [float(v) for v in T[:3, 3]], [float(x), float(y), float(z), float(w)]


def _tangent_to_ros(world_T_obj: np.ndarray) -> np.ndarray:
    """The Jacobian from vtloc's pose tangent [rotation, translation] (GTSAM Pose3, in the object frame)
    to ROS's [x, y, z, rotation about X, Y, Z] (fixed axes of the parent frame): T·exp([ω, v]) moves the
    position by R v and turns about the world axes by R ω."""
    R = np.asarray(world_T_obj, dtype=np.float64)[:3, :3]
    J = np.zeros((6, 6))
    J[:3, 3:] = R
    J[3:, :3] = R
    return J


def ros_covariance(world_T_obj: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """vtloc's 6×6 pose covariance → the row-major 36 of a ``geometry_msgs/PoseWithCovariance``."""
    J = _tangent_to_ros(world_T_obj)
    return (J @ np.asarray(cov, dtype=np.float64) @ J.T).reshape(-1)


def vtloc_covariance(world_T_obj: np.ndarray, ros36) -> np.ndarray:
    """The inverse of ``ros_covariance`` (the Jacobian is orthogonal)."""
    J = _tangent_to_ros(world_T_obj)
    return J.T @ np.asarray(ros36, dtype=np.float64).reshape(6, 6) @ J


# ------------------------------------------------------------------ images

def image_array(msg, what: str) -> np.ndarray:
    """A sensor_msgs/Image as HxW or HxWxC in native byte order, row padding removed."""
    enc = str(msg.encoding)
    if enc not in _IMAGE_ENCODINGS:
        raise BadMessageError(f"{what}: unsupported image encoding {enc!r}")
    dtype, channels = _IMAGE_ENCODINGS[enc]
    dtype = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    w, h = int(msg.width), int(msg.height)
    row = w * channels * dtype.itemsize
    step = int(msg.step) or row
    data = np.asarray(msg.data, dtype=np.uint8)
    if w <= 0 or h <= 0 or step < row or data.size < step * h or w * h > MAX_IMAGE_PIXELS:
        raise BadMessageError(f"{what}: {w}x{h} {enc} image with step {msg.step} does not fit its {data.size} bytes")
    rows = data[:step * h].reshape(h, step)[:, :row]
    arr = np.ascontiguousarray(rows).view(dtype).reshape((h, w, channels) if channels > 1 else (h, w))
    return arr.astype(dtype.newbyteorder("="), copy=False)


def rgb_from_image(msg, what: str, bgr: bool | None = None) -> np.ndarray:
    """A colour sensor_msgs/Image as HxWx3 RGB uint8. ``bgr`` forces the channel order (None: by the
    encoding, where 8UC3 and 8UC4 count as OpenCV's BGR)."""
    arr = image_array(msg, what)
    if arr.dtype != np.uint8:
        raise BadMessageError(f"{what}: colour image has encoding {msg.encoding!r}, not 8-bit")
    if arr.ndim == 2:
        return np.repeat(arr[:, :, None], 3, axis=2)
    arr = arr[:, :, :3]
    if bgr is None:
        bgr = str(msg.encoding) in ("bgr8", "bgra8", "8UC3", "8UC4")
    return np.ascontiguousarray(arr[:, :, ::-1] if bgr else arr)


def rgb_from_compressed(msg, what: str) -> np.ndarray | EncodedRGB:
    """A sensor_msgs/CompressedImage (JPEG or PNG) as RGB, decoded when first used if its header states
    its size (most replayed frames are never used)."""
    data = bytes(np.asarray(msg.data, dtype=np.uint8))
    size = claimed_size(data)
    if size is not None:
        if size[0] * size[1] > MAX_IMAGE_PIXELS or min(size) == 0:
            raise BadMessageError(f"{what}: compressed image header claims {size[1]}x{size[0]} pixels")
        return EncodedRGB(data, size, what)
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if data else None
    if bgr is None:
        raise BadMessageError(f"{what}: undecodable {msg.format or 'compressed'} image ({len(data)} bytes)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def depth_mm_from_image(msg, scale_mm: float, what: str) -> np.ndarray:
    """A depth sensor_msgs/Image as uint16 millimetres (0 = invalid): 16UC1/mono16 in units of
    ``scale_mm`` millimetres, 32FC1 in metres."""
    arr = image_array(msg, what)
    if arr.ndim != 2 or arr.dtype not in (np.uint16, np.float32):
        raise BadMessageError(f"{what}: depth image has encoding {msg.encoding!r}, not 16UC1 or 32FC1")
    return _to_mm(arr, scale_mm if arr.dtype == np.uint16 else 1000.0)


def depth_mm_from_compressed(msg, scale_mm: float, what: str) -> np.ndarray:
    """Depth from a CompressedImage: the ``compressedDepth`` transport (a 12-byte header, then a PNG of
    16UC1, or of quantized inverse depth for 32FC1), or a plain 16-bit PNG."""
    data = bytes(np.asarray(msg.data, dtype=np.uint8))
    fmt = str(msg.format)
    start = data.find(_PNG, 0, 64)
    if start < 0:
        raise BadMessageError(f"{what}: {fmt!r} depth holds no PNG (RVL and other codecs are not read)")
    png = cv2.imdecode(np.frombuffer(data[start:], np.uint8), cv2.IMREAD_UNCHANGED)
    if png is None or png.ndim != 2 or png.dtype != np.uint16:
        raise BadMessageError(f"{what}: {fmt!r} depth is not a 16-bit single-channel PNG")
    if "compressedDepth" in fmt and fmt.split(";")[0].strip() == "32FC1":
        if start < 12:
            raise BadMessageError(f"{what}: compressedDepth header is {start} bytes, 12 expected")
        _format, quant_a, quant_b = struct.unpack_from("<iff", data, 0)
        valid = png > 0
        metres = np.zeros(png.shape, np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            metres[valid] = quant_a / (png[valid].astype(np.float32) - quant_b)
        return _to_mm(metres, 1000.0)
    return _to_mm(png, scale_mm)


def _to_mm(arr: np.ndarray, scale_mm: float) -> np.ndarray:
    if arr.dtype == np.uint16 and scale_mm == 1.0:
        return np.ascontiguousarray(arr)
    mm = arr.astype(np.float64) * scale_mm
    mm[~np.isfinite(mm) | (mm <= 0)] = 0.0
    return np.clip(np.rint(mm), 0, 65535).astype(np.uint16)


# ------------------------------------------------------------------ camera_info

def intrinsics(msg, what: str) -> dict:
    """sensor_msgs/CameraInfo → the rig camera's ``width, height, fx, fy, cx, cy, distortion``."""
    k = [float(v) for v in msg.k]
    d = [float(v) for v in msg.d]
    model = str(msg.distortion_model)
    if len(k) != 9 or not (k[0] > 0 and k[4] > 0):
        raise BadMessageError(f"{what}: camera_info has no calibration (K = {k})")
    if model not in ("plumb_bob", "rational_polynomial", ""):
        raise BadMessageError(f"{what}: distortion model {model!r} is not OpenCV's pinhole model")
    if not d:
        d = [0.0] * 5
    if len(d) not in (4, 5, 8):
        raise BadMessageError(f"{what}: {len(d)} distortion coefficients (4, 5 or 8 expected)")
    if not np.all(np.isfinite(k + d)):
        raise BadMessageError(f"{what}: camera_info holds non-finite values")
    return {"width": int(msg.width), "height": int(msg.height), "fx": k[0], "fy": k[4], "cx": k[2], "cy": k[5],
            "distortion": d}
