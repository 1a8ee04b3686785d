"""Dense optical flow between two frames of one camera.

The paper used OpenCV's dense Lucas-Kanade, ``cv2.optflow.calcOpticalFlowSparseToDense``, which lives in
opencv-contrib. Core OpenCV's DIS flow is the default here; the contrib function is used when asked for
and installed. Flow is returned as an H×W×2 float32 array (dx along columns, dy along rows) such that
pixel (u, v) of the first frame moves to (u + dx, v + dy) in the second.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from vtloc.frontends.core.errors import InputError

log = logging.getLogger(__name__)

FlowAlgorithm = Literal["dis", "sparse_to_dense"]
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

    def __post_init__(self):
        if self.dis_preset not in _DIS_PRESETS:
            raise ValueError(f"dis_preset: {self.dis_preset!r} is not one of {sorted(_DIS_PRESETS)}")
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
    if config.algorithm == "sparse_to_dense":
        if not contrib_available():
            raise InputError("flow: algorithm 'sparse_to_dense' needs opencv-contrib, which is not installed")
        flow = cv2.optflow.calcOpticalFlowSparseToDense(g0, g1)
    else:
        dis = cv2.DISOpticalFlow_create(_DIS_PRESETS[config.dis_preset])
        flow = dis.calc(g0, g1, None)
    return np.asarray(flow, dtype=np.float32)


def paper_flow_config() -> FlowConfig:
    """The paper's flow: contrib sparse-to-dense LK when installed, DIS otherwise."""
    if contrib_available():
        return FlowConfig(algorithm="sparse_to_dense")
    return FlowConfig(algorithm="dis", dis_preset="medium")
