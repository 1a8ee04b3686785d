"""Orientation-binned, truncated, orientation-smoothed distance tensor.

For observed edge pixels binned by line orientation over [0, π), each bin gets a distance transform. The
bins are then smoothed across orientation, D_k = min_j (DT_j + λ·|k − j|) on the circle (the directional
chamfer tensor of Liu et al. and D2CO), truncated at τ pixels and blurred slightly so that the spatial
gradient is continuous. Lookups are bilinear in (u, v) and linear between the two nearest orientation
bins; they return the distance and its spatial gradient ∂D/∂(u, v), the first factor of the Jacobian.
Only a region of interest around the observed edges is built, which keeps a build to a few ms.

Lookups are the solver's innermost call, on a few hundred points at a time, where numpy's per-call
overhead outweighs the arithmetic; scipy's ``map_coordinates`` (order 1: trilinear in bin, v, u, in
double precision) does each channel in one C call. The bin axis is stored closed, bin n repeating bin 0,
so that interpolating between the last bin and the first needs no wrap.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.edges.images import EdgeImage


@dataclass
class DistanceTensor:
    table: np.ndarray          # 3 × (n_bins + 1) × H × W float32: distance, ∂D/∂u, ∂D/∂v (px)
    origin: tuple[int, int]    # (u0, v0) of the ROI's first pixel in the full image
    truncate_px: float
    labels: np.ndarray         # n_bins × H × W int32: the nearest same-bin edge pixel's label (0: none)
    members: np.ndarray        # n_bins × (1 + max count) int64: edge point index of each label, −1 at 0
    edge_points: np.ndarray    # M×2 sub-pixel edge positions (full-image px)
    edge_normals: np.ndarray   # M×2 unit normals

    @property
    def n_bins(self) -> int:
        return self.table.shape[1] - 1

    @classmethod
    def build(cls, edges: EdgeImage, n_bins: int = 12, truncate_px: float = 20.0,
              orientation_penalty_px: float = 4.0, margin_px: int | None = None,
              blur_sigma_px: float = 1.0) -> DistanceTensor:
        """Build the tensor from an ``EdgeImage`` (raises ``InputError`` on an invalid one)."""
        if not edges.valid:
            raise InputError(f"distance tensor: edge image is invalid ({edges.reason})")
        if n_bins < 2:
            raise InputError(f"distance tensor: n_bins must be at least 2, got {n_bins}")
        h, w = edges.shape
        # Beyond the truncation distance (the chamfer transform may overstate it by a few %) plus the
        # blur's reach, the tensor is flat at τ with zero gradient, which is what a lookup outside reads:
        # a wider margin would only add pixels to transform.
        if margin_px is None:
            margin = int(np.ceil(1.05 * truncate_px + 4 * max(blur_sigma_px, 0.0))) + 2
        else:
            margin = int(margin_px)
        uv_px, point_angles = edges.points()
        u0, u1 = max(0, int(uv_px[:, 0].min()) - margin), min(w, int(uv_px[:, 0].max()) + margin + 1)
        v0, v1 = max(0, int(uv_px[:, 1].min()) - margin), min(h, int(uv_px[:, 1].max()) + margin + 1)
        # Bin the edge pixels by orientation (bins centred on k·π/n) and stamp each bin's pixels as the
        # zeros of its distance transform; the edge points come in the same row-major order.
        point_bins = _bin_of(point_angles, n_bins)
        rows = uv_px[:, 1].astype(np.int64) - v0
        cols = uv_px[:, 0].astype(np.int64) - u0
        src = np.ones((n_bins, v1 - v0, u1 - u0), np.uint8)
        src[point_bins, rows, cols] = 0
        big = np.float32(truncate_px + orientation_penalty_px * n_bins)
        dist = np.empty(src.shape, np.float32)
        labels = np.zeros(src.shape, np.int32)
        counts = np.bincount(point_bins, minlength=n_bins)
        # members[k, l]: the edge point whose pixel is bin k's l-th zero pixel (labels count them from 1
        # in row-major order, as the points come); column 0 (no label) is -1. Mapping labels at query
        # time, for the few samples asked about, is cheaper than mapping the whole ROI here.
        members = np.full((n_bins, int(counts.max()) + 1), -1, np.int64)
        for k in range(n_bins):
            if counts[k]:
                members[k, 1:counts[k] + 1] = np.flatnonzero(point_bins == k)
                dist[k], labels[k] = cv2.distanceTransformWithLabels(
                    src[k], cv2.DIST_L2, cv2.DIST_MASK_5, labelType=cv2.DIST_LABEL_PIXEL)
            else:
                dist[k] = big
        dist = _smooth_orientation(dist, np.float32(orientation_penalty_px))
        np.minimum(dist, np.float32(truncate_px), out=dist)
        if blur_sigma_px > 0:
            for k in range(n_bins):
                dist[k] = cv2.GaussianBlur(dist[k], (0, 0), blur_sigma_px)
        table = np.empty((3, n_bins + 1, *dist.shape[1:]), np.float32)
        table[0, :n_bins] = dist
        for k in range(n_bins):   # central differences (zero on the border: OpenCV's reflect-101)
            cv2.Sobel(dist[k], cv2.CV_32F, 1, 0, dst=table[1, k], ksize=1, scale=0.5)
            cv2.Sobel(dist[k], cv2.CV_32F, 0, 1, dst=table[2, k], ksize=1, scale=0.5)
        table[:, n_bins] = table[:, 0]
        points, normals = edges.subpixel_points()
        return cls(table, (int(u0), int(v0)), float(truncate_px), labels, members, points, normals)

    def _coords(self, uv: np.ndarray, line_angle: np.ndarray) -> np.ndarray:
        """(bin, v, u) table coordinates (3×N) of pixel positions and edge-line angles."""
        uv = np.asarray(uv, dtype=np.float64)
        c = np.empty((3, len(uv)))
        np.multiply(np.mod(line_angle, np.pi), self.n_bins / np.pi, out=c[0])
        np.subtract(uv[:, 1], self.origin[1], out=c[1])
        np.subtract(uv[:, 0], self.origin[0], out=c[2])
        return c

    def _read(self, channel: int, coords: np.ndarray, outside: float) -> np.ndarray:
        # mode "constant": points outside the table (or NaN) read ``outside``, those inside interpolate.
        return ndimage.map_coordinates(self.table[channel], coords, output=np.float64, order=1,
                                       mode="constant", cval=outside, prefilter=False)

    def lookup(self, uv: np.ndarray, line_angle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance (N,) and spatial gradient (N×2) at pixel positions ``uv`` for edge-line angles (rad).

        Points outside the tensor read the truncation distance with a zero gradient.
        """
        c = self._coords(uv, line_angle)
        return self._read(0, c, self.truncate_px), np.column_stack([self._read(1, c, 0.0), self._read(2, c, 0.0)])

    def lookup_distance(self, uv: np.ndarray, line_angle: np.ndarray) -> np.ndarray:
        """The distance alone, as ``lookup`` gives it (for trial steps, which need no gradient)."""
        return self._read(0, self._coords(uv, line_angle), self.truncate_px)

    def nearest_edges(self, uv: np.ndarray, line_angle: np.ndarray, max_px: float = 3.0):
        """Nearest observed edge point of a similar orientation (its bin or a neighbour) for each position.

        Returns (points N×2, normals N×2, found N bool); ``found`` is False outside the tensor, where no
        such edge exists, or where the nearest one is farther than ``max_px``.
        """
        uv = np.asarray(uv, dtype=np.float64)
        nb, h, w = self.labels.shape
        xy = np.round(uv - self.origin)
        inside = (xy[:, 0] >= 0) & (xy[:, 0] < w) & (xy[:, 1] >= 0) & (xy[:, 1] < h)   # False for NaN
        xy[~inside] = 0
        pixel = xy.astype(np.int64) @ (1, w)
        # The sample's bin and its two neighbours; flat indices, since np.take beats fancy indexing.
        bins = (_bin_of(line_angle, nb)[:, None] + (-1, 0, 1)) % nb                      # N×3
        label = np.take(self.labels, bins * (h * w) + pixel[:, None])
        idx = np.take(self.members, bins * self.members.shape[1] + label)               # N×3, −1: none
        idx[~inside] = -1
        diff = np.take(self.edge_points, np.maximum(idx, 0), axis=0) - uv[:, None, :]
        d2 = np.einsum("nkc,nkc->nk", diff, diff)
        d2[idx < 0] = np.inf
        pick = np.argmin(d2, axis=1)
        rows = np.arange(len(uv))
        found = d2[rows, pick] <= max_px * max_px
        safe = np.where(found, idx[rows, pick], 0)
        return self.edge_points[safe], self.edge_normals[safe], found


def _bin_of(angle: np.ndarray, n_bins: int) -> np.ndarray:
    """Orientation bin (bins centred on k·π/n) of line angles in rad."""
    return np.mod(np.round(np.asarray(angle, np.float32) / np.float32(np.pi / n_bins)).astype(np.int64), n_bins)


def _smooth_orientation(dist: np.ndarray, penalty: np.float32) -> np.ndarray:
    """D_k = min_j (D_j + penalty·circular|k − j|) by forward and backward sweeps around the circle."""
    n = dist.shape[0]
    out = dist.copy()
    for _ in range(2):  # two laps so that the wrap-around propagates fully
        for k in range(1, n + 1):
            np.minimum(out[k % n], out[k - 1] + penalty, out=out[k % n])
        for k in range(n - 2, -2, -1):
            np.minimum(out[k % n], out[(k + 1) % n] + penalty, out=out[k % n])
    return out
