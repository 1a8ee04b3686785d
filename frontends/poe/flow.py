"""Optical flow between two frames of one camera: dense, or sparse at chosen points.

The paper used OpenCV's dense Lucas-Kanade, ``cv2.optflow.calcOpticalFlowSparseToDense``, which lives in
opencv-contrib. Core OpenCV's DIS flow is the dense default here; the contrib function is used when asked
for and installed. Dense flow is returned as an H×W×2 float32 array (dx along columns, dy along rows)
such that pixel (u, v) of the first frame moves to (u + dx, v + dy) in the second.

The improved POE needs the flow at a few hundred points only, and ``track_points`` gives it with
pyramidal Lucas-Kanade (``algorithm="lk"``). Against the exact table-plane motion of simulated descents,
LK with a 15 px window at points 18 px apart erred by 0.043 px (median), as DIS medium did, in a fourth
of DIS's time; its errors, from windows that do not overlap, are nearly independent, where DIS's are
correlated over about 48 px. DIS at a coarser level (finest scale 2) doubled the error, and so doubled
``bench poe``'s 1 cm spread; DIS's fast preset did the same.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from vtloc.frontends.core.errors import InputError

log = logging.getLogger(__name__)

FlowAlgorithm = Literal["dis", "sparse_to_dense", "lk"]
_DIS_PRESETS = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}


@dataclass(frozen=True)
class FlowConfig:
    algorithm: FlowAlgorithm = "dis"
    dis_preset: str = "medium"           # "ultrafast" ≈ 6 ms, "medium" ≈ 35 ms per 640×480 pair here
    blur_sigma_px: float = 0.0           # optional pre-blur against sensor noise
    # "lk": the tracked window. 21 px erred less on the plane (0.035 px) but more in `bench poe` (1 cm
    # windows 4.61/4.82 px against 4.42/4.66 at 15 px) and cost 1.6x
    lk_window_px: int = 15
    lk_levels: int = 3                   # "lk": pyramid levels above the image (motion up to ~80 px)

    def __post_init__(self):
        if self.dis_preset not in _DIS_PRESETS:
            raise ValueError(f"dis_preset: {self.dis_preset!r} is not one of {sorted(_DIS_PRESETS)}")
        if self.lk_window_px < 5 or self.lk_window_px % 2 == 0:
            raise ValueError(f"lk_window_px: must be odd and at least 5, got {self.lk_window_px}")
        if not 0 <= self.lk_levels <= 6:
            raise ValueError(f"lk_levels: must be 0..6, got {self.lk_levels}")
        if self.blur_sigma_px < 0:
            raise ValueError(f"blur_sigma_px: must be >= 0, got {self.blur_sigma_px}")


def contrib_available() -> bool:
    """True when opencv-contrib's sparse-to-dense Lucas-Kanade is importable."""
    return hasattr(cv2, "optflow") and hasattr(cv2.optflow, "calcOpticalFlowSparseToDense")


def to_gray(image: np.ndarray, what: str = "image") -> np.ndarray:
    """An RGB uint8 or gray uint8 image as a contiguous gray uint8 array; raises InputError otherwise."""
    arr = np.asarray(image)
    if arr.dtype != np.uint8 or arr.size == 0:
        raise InputError(f"{what}: expected a uint8 image, got {arr.dtype} {arr.shape}")
    if arr.ndim == 3 and arr.shape[2] == 3:
        return cv2.cvtColor(arr, cv2.COLOR_RGB2GRAY)
    if arr.ndim == 2:
        return np.ascontiguousarray(arr)
    raise InputError(f"{what}: expected HxW or HxWx3, got shape {arr.shape}")


def dense_flow(image0: np.ndarray, image1: np.ndarray, config: FlowConfig = FlowConfig()) -> np.ndarray:
    """Dense flow from image0 to image1 (RGB or gray uint8, same size) as H×W×2 float32."""
    g0 = to_gray(image0, "flow image0")
    g1 = to_gray(image1, "flow image1")
    if g0.shape != g1.shape:
        raise InputError(f"flow: frame sizes differ, {g0.shape} vs {g1.shape}")
    if config.blur_sigma_px > 0:
        g0 = cv2.GaussianBlur(g0, (0, 0), config.blur_sigma_px)
        g1 = cv2.GaussianBlur(g1, (0, 0), config.blur_sigma_px)
    if config.algorithm == "lk":
        raise InputError("flow: algorithm 'lk' is sparse; use track_points")
    if config.algorithm == "sparse_to_dense":
        if not contrib_available():
            raise InputError("flow: algorithm 'sparse_to_dense' needs opencv-contrib, which is not installed")
        flow = cv2.optflow.calcOpticalFlowSparseToDense(g0, g1)
    else:
        flow = _dis(config).calc(g0, g1, None)
    return np.asarray(flow, dtype=np.float32)


_LK_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)


def track_points(image0: np.ndarray, image1: np.ndarray, points: np.ndarray, config: FlowConfig = FlowConfig()):
    """Where ``points`` (N×2 pixels of image0) move in image1, by pyramidal Lucas-Kanade.

    Returns (p0, p1), N'×2 float64 each: the points LK tracked (lost ones, e.g. in textureless patches
    whose gradients LK refuses, are left out) and where they went.
    """
    g0 = to_gray(image0, "flow image0")
    g1 = to_gray(image1, "flow image1")
    if g0.shape != g1.shape:
        raise InputError(f"flow: frame sizes differ, {g0.shape} vs {g1.shape}")
    if config.blur_sigma_px > 0:
        g0 = cv2.GaussianBlur(g0, (0, 0), config.blur_sigma_px)
        g1 = cv2.GaussianBlur(g1, (0, 0), config.blur_sigma_px)
    p0 = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 1, 2)
    if len(p0) == 0:
        return np.zeros((0, 2)), np.zeros((0, 2))
    win = (config.lk_window_px, config.lk_window_px)
    p1, status, _ = cv2.calcOpticalFlowPyrLK(g0, g1, p0, None, winSize=win, maxLevel=config.lk_levels,
                                             criteria=_LK_CRITERIA)
    p0, p1 = p0.reshape(-1, 2).astype(np.float64), p1.reshape(-1, 2).astype(np.float64)
    keep = status.ravel().astype(bool) & np.all(np.isfinite(p1), axis=1)
    return p0[keep], p1[keep]


_local = threading.local()


def _dis(config: FlowConfig):
    """This thread's DIS instance for ``config`` (one calc at a time per instance; every calc starts
    from zero flow, so reuse does not change the result)."""
    cache = getattr(_local, "dis", None)
    if cache is None:
        cache = _local.dis = {}
    dis = cache.get(config.dis_preset)
    if dis is None:
        dis = cache[config.dis_preset] = cv2.DISOpticalFlow_create(_DIS_PRESETS[config.dis_preset])
    return dis


def paper_flow_config() -> FlowConfig:
    """The paper's flow: contrib sparse-to-dense LK when installed, DIS otherwise."""
    if contrib_available():
        return FlowConfig(algorithm="sparse_to_dense")
    return FlowConfig(algorithm="dis", dis_preset="medium")
