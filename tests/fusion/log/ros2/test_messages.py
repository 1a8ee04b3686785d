"""ROS messages to vtloc's arrays: stamps by source and offset, colour orders, depth units and transports."""

from __future__ import annotations

import struct
from types import SimpleNamespace as NS

import cv2
import numpy as np
import pytest

from vtloc.fusion.log.codec import BadMessageError
from vtloc.fusion.log.ros2 import messages
from vtloc.fusion.log.ros2.stream import Counters, stamp_of
from vtloc.fusion.log.ros2.topic_map import StampConfig


def image(arr: np.ndarray, encoding: str, pad: int = 0, bigendian: bool = False):
    arr = np.ascontiguousarray(arr.astype(arr.dtype.newbyteorder(">" if bigendian else "<")))
    h = arr.shape[0]
    rows = arr.reshape(h, -1).view(np.uint8)
    data = np.hstack([rows, np.zeros((h, pad), np.uint8)]).reshape(-1)
    return NS(encoding=encoding, width=arr.shape[1], height=h, step=rows.shape[1] + pad,
              is_bigendian=int(bigendian), data=data)


def test_stamps_by_source_offset_and_zero_header():
    c = Counters()
    assert stamp_of(5_000, 9_000, StampConfig("header", 1.5), "/t", c) == 5_000 + 1_500_000
    assert stamp_of(5_000, 9_000, StampConfig("log", -0.001), "/t", c) == 9_000 - 1_000
    assert stamp_of(0, 9_000, StampConfig(), "/g", c) == 9_000 and c.log_time_stamps == {"/g": 1}
    with pytest.raises(BadMessageError, match="negative"):
        stamp_of(10, 0, StampConfig("header", -1.0), "/t", c)


def test_colour_orders_padding_and_mono():
    rgb = np.random.default_rng(0).integers(0, 256, (4, 5, 3), dtype=np.uint8)
    assert np.array_equal(messages.rgb_from_image(image(rgb, "rgb8", pad=3), "c"), rgb)
    assert np.array_equal(messages.rgb_from_image(image(rgb[:, :, ::-1], "bgr8"), "c"), rgb)
    assert np.array_equal(messages.rgb_from_image(image(rgb[:, :, ::-1], "8UC3"), "c"), rgb)   # OpenCV's order
    assert np.array_equal(messages.rgb_from_image(image(rgb, "8UC3"), "c", bgr=False), rgb)
    mono = messages.rgb_from_image(image(rgb[:, :, 0], "mono8"), "c")
    assert mono.shape == (4, 5, 3) and np.array_equal(mono[:, :, 2], rgb[:, :, 0])
    with pytest.raises(BadMessageError, match="unsupported image encoding 'yuv422'"):
        messages.rgb_from_image(image(rgb, "yuv422"), "c")
    short = image(rgb, "rgb8")
    short.data = short.data[:-1]
    with pytest.raises(BadMessageError, match="does not fit"):
        messages.rgb_from_image(short, "c")


def test_depth_units_and_transports():
    mm = np.array([[0, 250, 1000], [3000, 65535, 7]], np.uint16)
    assert np.array_equal(messages.depth_mm_from_image(image(mm, "16UC1"), 1.0, "d"), mm)
    assert np.array_equal(messages.depth_mm_from_image(image(mm, "16UC1", bigendian=True), 1.0, "d"), mm)
    quarter = messages.depth_mm_from_image(image(np.array([[4, 8]], np.uint16), "16UC1"), 0.25, "d")
    assert quarter.tolist() == [[1, 2]]                               # 0.25 mm units (an L515)
    metres = np.array([[0.25, np.nan, -1.0, 1.0]], np.float32)
    assert messages.depth_mm_from_image(image(metres, "32FC1"), 1.0, "d").tolist() == [[250, 0, 0, 1000]]
    png = cv2.imencode(".png", mm)[1].tobytes()
    packed = NS(format="16UC1; compressedDepth png", data=np.frombuffer(struct.pack("<iff", 0, 0, 0) + png, np.uint8))
    assert np.array_equal(messages.depth_mm_from_compressed(packed, 1.0, "d"), mm)
    # 32FC1 compressedDepth: quantized inverse depth, depth = a / (v - b)
    a, b = 10.0, 2.0
    z = np.array([[0.5, 1.0]], np.float32)
    v = np.rint(a / z + b).astype(np.uint16)
    inv = NS(format="32FC1; compressedDepth png",
             data=np.frombuffer(struct.pack("<iff", 0, a, b) + cv2.imencode(".png", v)[1].tobytes(), np.uint8))
    assert messages.depth_mm_from_compressed(inv, 1.0, "d").tolist() == [[500, 1000]]
    with pytest.raises(BadMessageError, match="holds no PNG"):
        messages.depth_mm_from_compressed(NS(format="16UC1; compressedDepth rvl", data=np.zeros(20, np.uint8)),
                                          1.0, "d")


def test_camera_info_and_the_ros_covariance_axes():
    info = NS(k=[500.0, 0, 320, 0, 510.0, 240, 0, 0, 1], d=[], distortion_model="plumb_bob", width=640, height=480)
    assert messages.intrinsics(info, "i") == {"width": 640, "height": 480, "fx": 500.0, "fy": 510.0, "cx": 320.0,
                                              "cy": 240.0, "distortion": [0.0] * 5}
    with pytest.raises(BadMessageError, match="no calibration"):
        messages.intrinsics(NS(k=[0.0] * 9, d=[], distortion_model="", width=1, height=1), "i")
    with pytest.raises(BadMessageError, match="equidistant"):
        messages.intrinsics(NS(k=info.k, d=[0.0] * 4, distortion_model="equidistant", width=1, height=1), "i")
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.0, 0.0, np.pi / 2]).as_matrix()
    cov = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])                   # [rotation xyz, translation xyz], object axes
    ros = messages.ros_covariance(T, cov).reshape(6, 6)
    # turned 90 deg about z: the object's x is the world's y; ROS puts translation first
    np.testing.assert_allclose(np.diag(ros), [5.0, 4.0, 6.0, 2.0, 1.0, 3.0], atol=1e-12)
    np.testing.assert_allclose(messages.vtloc_covariance(T, ros.reshape(-1)), cov, atol=1e-12)
