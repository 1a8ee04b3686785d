"""Observed edge images for the edge-based pose frontends.

Two sources, one result type:
- colour edges: Canny on the grey image of a matte white object against the black background;
- depth edges: discontinuities of the RGB-D depth, usable only inside the depth's reliable range.

The hand-over between them follows the paper: depth edges while the object is farther than about 20 cm
(and the depth is valid there), colour edges closer. Each edge pixel carries the orientation of the edge
*line* in [0, π), the quantity both the model edges and the distance tensor are indexed by. Bad input
(wrong size, NaN depth, a blank image) gives an invalid ``EdgeImage`` with a reason, never an exception.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

log = logging.getLogger(__name__)

HANDOVER_M = 0.20          # the paper hands over from depth edges to colour edges at about 20 cm
MIN_EDGE_PIXELS = 20       # fewer edge pixels than this is no usable edge image


@dataclass
class EdgeImage:
    """Edge pixels of one image: a boolean mask and the edge-line orientation (rad, [0, π)) per pixel."""

    mask: np.ndarray                 # HxW bool
    line_angle: np.ndarray           # HxW float32, valid where mask
    source: str                      # "color" or "depth"
    valid: bool = True
    reason: str = ""
    gx: np.ndarray | None = None     # HxW float32 image gradient the edges came from (for sub-pixel refinement)
    gy: np.ndarray | None = None
    grey: np.ndarray | None = None   # HxW float32 unblurred intensity (colour edges), for outline crossings

    @property
    def shape(self) -> tuple[int, int]:
        return self.mask.shape

    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """(N×2 pixel coordinates (u, v), N line angles) of the edge pixels, in row-major order.

        Computed once (the mask is not meant to change afterwards); callers get copies.
        """
        cached = getattr(self, "_points", None)
        if cached is None or cached[0].shape[0] != int(np.count_nonzero(self.mask)):
            v, u = np.nonzero(self.mask)
            cached = (np.column_stack([u, v]).astype(np.float64), self.line_angle[v, u].astype(np.float64))
            self._points = cached
        return cached[0].copy(), cached[1].copy()

    def subpixel_points(self) -> tuple[np.ndarray, np.ndarray]:
        """Edge positions refined along the gradient (N×2) and unit edge normals (N×2), row-major order.

        Canny marks the pixel on one side of a step; the gradient magnitude peaks between pixels. A
        parabola through the magnitude at −1, 0, +1 px along the normal places the edge to ~0.1 px.
        Without a stored gradient the pixel centres and the normals from ``line_angle`` are returned.
        """
        uv, angle = self.points()
        normals = np.column_stack([-np.sin(angle), np.cos(angle)])
        if self.gx is None or self.gy is None:
            return uv, normals
        v, u = uv[:, 1].astype(int), uv[:, 0].astype(int)
        g = np.column_stack([self.gx[v, u], self.gy[v, u]]).astype(np.float64)
        norm = np.linalg.norm(g, axis=1)
        ok = norm > 1e-9
        normals[ok] = g[ok] / norm[ok, None]
        samples = []
        for step in (-1.0, 0.0, 1.0):
            q = uv + step * normals
            samples.append(np.hypot(_sample(self.gx, q[:, 0], q[:, 1]), _sample(self.gy, q[:, 0], q[:, 1])))
        m0, m1, m2 = (np.asarray(x, dtype=np.float64) for x in samples)
        denom = m0 - 2 * m1 + m2
        offset = np.where(denom < -1e-9, 0.5 * (m0 - m2) / np.where(denom < -1e-9, denom, -1.0), 0.0)
        offset = np.clip(offset, -0.5, 0.5)
        if self.grey is not None:
            outline, crossing = self._outline_crossings(uv, normals)
            offset = np.where(outline, crossing, offset)
        return uv + offset[:, None] * normals, normals

    def _outline_crossings(self, uv: np.ndarray, normals: np.ndarray, dark_level: float = 25.0,
                           reach_px: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
        """Outline edges (dark background on one side) located at half their first intensity step.

        Against the black background the outline is a step from background to the object's first
        pixel; shading that keeps rising inside a curved object (limb darkening) pulls the gradient
        peak inward by up to half a pixel, which biases depth for small objects. Half of the first
        step, found on the bilinear profile along the normal, is unbiased for an aliased step.
        Returns (is_outline N bool, offset along the normal N).
        """
        steps = np.arange(-reach_px, reach_px + 1e-9, 0.25)
        q = uv[:, None, :] + steps[None, :, None] * normals[:, None, :]
        prof = _sample(self.grey, q[..., 0], q[..., 1])
        rows = np.arange(len(uv))
        dark = prof[:, 0]
        rises = prof - dark[:, None] > dark_level
        outline = (dark < dark_level) & rises.any(axis=1)
        first = np.argmax(rises, axis=1)

        def value_at(s_px):   # the profile, linearly interpolated at offsets s_px (N,)
            x = np.clip((s_px - steps[0]) / 0.25, 0, len(steps) - 1.001)
            i = x.astype(int)
            return prof[rows, i] * (1 - (x - i)) + prof[rows, i + 1] * (x - i)

        def crossing_of(level):
            k = np.clip(np.argmax(prof >= level[:, None], axis=1), 1, len(steps) - 1)
            p0, p1 = prof[rows, k - 1], prof[rows, k]
            frac = np.where(p1 > p0, (level - p0) / np.maximum(p1 - p0, 1e-9), 0.0)
            return steps[k - 1] + np.clip(frac, 0.0, 1.0) * 0.25

        # The first object pixel's centre lies half a pixel past the outline: iterate level ↔ crossing.
        crossing = crossing_of(dark + 0.5 * (value_at(steps[first] + 0.5) - dark))
        for _ in range(2):
            crossing = crossing_of(dark + 0.5 * (value_at(crossing + 0.5) - dark))
        outline &= np.abs(crossing) <= reach_px - 1.0
        return outline, crossing

    @classmethod
    def invalid(cls, shape: tuple[int, int], source: str, reason: str) -> EdgeImage:
        h, w = tuple(shape[:2]) if len(shape) >= 2 and min(shape[:2]) > 0 else (1, 1)
        # an edge-less view is routine on an approach (object out of view, blur); the reason travels with it
        log.info("edge image invalid (%s): %s", source, reason)
        return cls(np.zeros((h, w), bool), np.zeros((h, w), np.float32), source, False, reason)


def _sample(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of a float32 image at arrays x, y (any shape).

    The points are laid out as rows of 16 and remapped in blocks, since OpenCV's remap takes maps of
    fewer than 32767 rows.
    """
    shape, n = x.shape, x.size
    pad = (-n) % 16
    xf = np.concatenate([x.reshape(-1), np.zeros(pad)]).astype(np.float32).reshape(-1, 16)
    yf = np.concatenate([y.reshape(-1), np.zeros(pad)]).astype(np.float32).reshape(-1, 16)
    blocks = [cv2.remap(img, xf[i:i + 30000], yf[i:i + 30000], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
              for i in range(0, len(xf), 30000)]
    return np.concatenate(blocks).reshape(-1)[:n].astype(np.float64).reshape(shape)


def _line_angle(gx: np.ndarray, gy: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Edge-line orientation in [0, π) from the image gradient (the line is perpendicular to it), at the
    edge pixels only (0 elsewhere): the arctangent of a whole frame cost 5 ms per image."""
    out = np.zeros(mask.shape, np.float32)
    out[mask] = np.mod(np.arctan2(gy[mask], gx[mask]) + np.pi / 2, np.pi)
    return out


def color_edges(rgb: np.ndarray, low: float = 40.0, high: float = 100.0,
                expected_shape: tuple[int, int] | None = None) -> EdgeImage:
    """Canny edges of an RGB uint8 image; orientation from the Sobel gradient of the blurred grey image."""
    arr = np.asarray(rgb)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8 or arr.size == 0:
        return EdgeImage.invalid(arr.shape, "color", f"expected an HxWx3 uint8 image, got {arr.dtype} {arr.shape}")
    if expected_shape is not None and arr.shape[:2] != tuple(expected_shape):
        return EdgeImage.invalid(arr.shape, "color",
                                 f"image size {arr.shape[1]}x{arr.shape[0]} differs from the camera's "
                                 f"{expected_shape[1]}x{expected_shape[0]}")
    grey = cv2.cvtColor(arr, cv2.COLOR_RGB2GRAY)
    if int(grey.max()) - int(grey.min()) < 10:
        return EdgeImage.invalid(arr.shape, "color", "blank image (no contrast)")
    blurred = cv2.GaussianBlur(grey, (5, 5), 1.0)
    mask = cv2.Canny(blurred, low, high, L2gradient=True) > 0
    gx = cv2.Sobel(blurred, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(blurred, cv2.CV_32F, 0, 1, ksize=3)
    return _checked(EdgeImage(mask, _line_angle(gx, gy, mask), "color", gx=gx, gy=gy,
                              grey=grey.astype(np.float32)))


def depth_edges(depth_m: np.ndarray, min_jump_m: float = 0.005, rel_jump: float = 0.02,
                min_range_m: float = 0.0, max_range_m: float = np.inf,
                expected_shape: tuple[int, int] | None = None) -> EdgeImage:
    """Depth discontinuities: pixels whose 4-neighbour lies farther by more than max(min_jump, rel·z).

    ``depth_m`` is metres with NaN or 0 meaning no return; no-return pixels count as infinitely far, so
    the object's outline against an empty background is an edge. The edge is marked on the near side.
    Depth outside [min_range_m, max_range_m] is treated as no return.
    """
    d = np.asarray(depth_m, dtype=np.float64)
    if d.ndim != 2 or d.size == 0:
        return EdgeImage.invalid(d.shape, "depth", f"expected an HxW depth map, got shape {d.shape}")
    if expected_shape is not None and d.shape != tuple(expected_shape):
        return EdgeImage.invalid(d.shape, "depth", f"depth size {d.shape[1]}x{d.shape[0]} differs from "
                                 f"the camera's {expected_shape[1]}x{expected_shape[0]}")
    if np.isinf(d).any() or (np.isnan(d).all()):
        return EdgeImage.invalid(d.shape, "depth", "depth map is all NaN or contains inf")
    valid = np.isfinite(d) & (d > 0) & (d >= min_range_m) & (d <= max_range_m)
    if valid.mean() < 0.002:
        return EdgeImage.invalid(d.shape, "depth", f"only {int(valid.sum())} valid depth pixels in range")
    far = np.where(valid, d, np.inf)
    mask = np.zeros(d.shape, bool)
    threshold = np.maximum(min_jump_m, rel_jump * np.where(valid, d, 0.0))
    # Each pixel against its 4 neighbours, by slices (the border rows and columns are cleared below).
    with np.errstate(invalid="ignore"):   # inf − inf between two empty pixels is no edge
        for here, there in (((slice(1, None),), (slice(None, -1),)), ((slice(None, -1),), (slice(1, None),)),
                            ((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
                            ((slice(None), slice(None, -1)), (slice(None), slice(1, None)))):
            mask[here] |= valid[here] & (far[there] - far[here] > threshold[here])
    # Orientation from the gradient of the depth with the empty background filled in far behind.
    filled = np.where(valid, d, np.nanmax(np.where(valid, d, np.nan)) + 0.5).astype(np.float32)
    filled = cv2.GaussianBlur(filled, (5, 5), 1.0)
    gx = cv2.Sobel(filled, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(filled, cv2.CV_32F, 0, 1, ksize=3)
    mask[[0, -1], :] = False
    mask[:, [0, -1]] = False
    return _checked(EdgeImage(mask, _line_angle(gx, gy, mask), "depth", gx=gx, gy=gy))


def _checked(edges: EdgeImage) -> EdgeImage:
    n = int(edges.mask.sum())
    if n < MIN_EDGE_PIXELS:
        return EdgeImage.invalid(edges.mask.shape, edges.source, f"only {n} edge pixels")
    return edges


def choose_source(range_m: float, has_depth: bool, depth_min_range_m: float,
                  handover_m: float = HANDOVER_M) -> str:
    """``"depth"`` beyond the hand-over range where the camera has valid depth, else ``"color"``."""
    if has_depth and np.isfinite(range_m) and range_m >= max(handover_m, depth_min_range_m):
        return "depth"
    return "color"


def frame_edges(rgb: np.ndarray, depth_m: np.ndarray | None, range_m: float, camera,
                handover_m: float = HANDOVER_M) -> EdgeImage:
    """Edges of one camera frame, from the source the hand-over rule picks for the expected range.

    Falls back to colour edges when the depth edges are unusable (too few valid returns, NaN map).
    ``camera`` is a ``vtloc.frontends.core.rig.CameraConfig``; the wide camera's images are undistorted first.
    """
    shape = (camera.height, camera.width)
    rgb = undistort_image(rgb, camera) if np.any(camera.dist_coeffs) else rgb
    source = choose_source(range_m, camera.has_depth and depth_m is not None, camera.depth_min_range_m, handover_m)
    if source == "depth":
        edges = depth_edges(depth_m, min_range_m=camera.depth_min_range_m,
                            max_range_m=camera.depth_max_range_m, expected_shape=shape)
        if edges.valid:
            return edges
        log.info("depth edges unusable (%s); using colour edges", edges.reason)
    return color_edges(rgb, expected_shape=shape)


@lru_cache(maxsize=8)
def _undistort_maps(K_bytes: bytes, dist_bytes: bytes, width: int, height: int):
    K = np.frombuffer(K_bytes).reshape(3, 3)
    dist = np.frombuffer(dist_bytes)
    return cv2.initUndistortRectifyMap(K, dist, None, K, (width, height), cv2.CV_32FC1)


def undistort_image(img: np.ndarray, camera) -> np.ndarray:
    """The image as a distortion-free pinhole camera with the same K would see it (bilinear remap)."""
    arr = np.asarray(img)
    if arr.ndim < 2 or arr.shape[:2] != (camera.height, camera.width):
        return arr  # the size check downstream reports it
    mx, my = _undistort_maps(np.ascontiguousarray(camera.K).tobytes(),
                             np.ascontiguousarray(camera.dist_coeffs).tobytes(), camera.width, camera.height)
    return cv2.remap(arr, mx, my, cv2.INTER_LINEAR)
