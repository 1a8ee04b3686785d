"""Orientation-binned, truncated, orientation-smoothed distance tensor (DESIGN §5.3, improved form).

For observed edge pixels binned by line orientation over [0, π), each bin gets a distance transform. The
bins are then smoothed across orientation, D_k = min_j (DT_j + λ·|k − j|) on the circle (the directional
chamfer tensor of Liu et al. and D2CO), truncated at τ pixels and blurred slightly so that the spatial
gradient is continuous. Lookups are bilinear in (u, v) and linear between the two nearest orientation
bins; they return the distance and its spatial gradient ∂D/∂(u, v), the first factor of the Jacobian.
Only a region of interest around the observed edges is built, which keeps a build to a few ms.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .edge_images import EdgeImage
from .errors import InputError


@dataclass
class DistanceTensor:
    table: np.ndarray          # n_bins × H × W × 3 float32: distance, ∂D/∂u, ∂D/∂v (px)
    origin: tuple[int, int]    # (u0, v0) of the ROI's first pixel in the full image
    truncate_px: float
    nearest: np.ndarray        # n_bins × H × W int32: index of the nearest same-bin edge point, −1 if none
    edge_points: np.ndarray    # M×2 sub-pixel edge positions (full-image px)
    edge_normals: np.ndarray   # M×2 unit normals

    @property
    def n_bins(self) -> int:
        return self.table.shape[0]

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
        margin = int(np.ceil(2 * truncate_px)) if margin_px is None else int(margin_px)
        uv_px, point_angles = edges.points()
        u0, u1 = max(0, int(uv_px[:, 0].min()) - margin), min(w, int(uv_px[:, 0].max()) + margin + 1)
        v0, v1 = max(0, int(uv_px[:, 1].min()) - margin), min(h, int(uv_px[:, 1].max()) + margin + 1)
        mask = edges.mask[v0:v1, u0:u1]
        angle = edges.line_angle[v0:v1, u0:u1]
        bins = np.mod(np.round(angle / (np.pi / n_bins)).astype(int), n_bins)
        big = np.float32(truncate_px + orientation_penalty_px * n_bins)
        dist = np.empty((n_bins, v1 - v0, u1 - u0), np.float32)
        nearest = np.full(dist.shape, -1, np.int32)
        points, normals = edges.subpixel_points()   # row-major, like the ROI pixels below
        point_bins = np.mod(np.round(point_angles.astype(np.float32) / (np.pi / n_bins)).astype(int), n_bins)
        for k in range(n_bins):
            members = np.flatnonzero(point_bins == k)
            if len(members):
                sel = mask & (bins == k)
                dist[k], labels = cv2.distanceTransformWithLabels(
                    (~sel).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_5, labelType=cv2.DIST_LABEL_PIXEL)
                # Labels number this bin's edge pixels 1.. in row-major order, as ``members`` lists them.
                nearest[k] = members[labels - 1]
            else:
                dist[k] = big
        dist = _smooth_orientation(dist, np.float32(orientation_penalty_px))
        np.minimum(dist, np.float32(truncate_px), out=dist)
        table = np.empty((*dist.shape, 3), np.float32)
        for k in range(n_bins):
            d = cv2.GaussianBlur(dist[k], (0, 0), blur_sigma_px) if blur_sigma_px > 0 else dist[k]
            table[k, ..., 0] = d
            table[k, ..., 1] = cv2.Sobel(d, cv2.CV_32F, 1, 0, ksize=1) * 0.5   # central differences
            table[k, ..., 2] = cv2.Sobel(d, cv2.CV_32F, 0, 1, ksize=1) * 0.5
        return cls(table, (int(u0), int(v0)), float(truncate_px), nearest, points, normals)

    def lookup(self, uv: np.ndarray, line_angle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance (N,) and spatial gradient (N×2) at pixel positions ``uv`` for edge-line angles (rad).

        Points outside the tensor read the truncation distance with a zero gradient.
        """
        uv = np.asarray(uv, dtype=np.float64)
        nb, h, w, _ = self.table.shape
        x = uv[:, 0] - self.origin[0]
        y = uv[:, 1] - self.origin[1]
        inside = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1) & np.isfinite(x) & np.isfinite(y)
        x = np.where(inside, x, 0.0)
        y = np.where(inside, y, 0.0)
        x0 = np.minimum(np.floor(x).astype(np.int64), w - 2) if w > 1 else np.zeros(len(x), np.int64)
        y0 = np.minimum(np.floor(y).astype(np.int64), h - 2) if h > 1 else np.zeros(len(y), np.int64)
        fx = (x - x0)[:, None]
        fy = (y - y0)[:, None]
        a = np.mod(np.asarray(line_angle, dtype=np.float64), np.pi) / (np.pi / nb)
        b0 = np.floor(a).astype(np.int64)
        fb = (a - b0)[:, None]
        b0 %= nb
        b1 = (b0 + 1) % nb
        flat = self.table.reshape(-1, 3)
        dx = 1 if w > 1 else 0
        dy = w if h > 1 else 0

        def bilinear(b):
            base = b * (h * w) + y0 * w + x0
            return ((flat[base] * (1 - fx) + flat[base + dx] * fx) * (1 - fy)
                    + (flat[base + dy] * (1 - fx) + flat[base + dy + dx] * fx) * fy)

        val = bilinear(b0) * (1 - fb) + bilinear(b1) * fb
        dist = np.where(inside, val[:, 0], self.truncate_px)
        grad = np.where(inside[:, None], val[:, 1:], 0.0)
        return dist, grad


    def nearest_edges(self, uv: np.ndarray, line_angle: np.ndarray, max_px: float = 3.0):
        """Nearest observed edge point of a similar orientation (its bin or a neighbour) for each position.

        Returns (points N×2, normals N×2, found N bool); ``found`` is False outside the tensor, where no
        such edge exists, or where the nearest one is farther than ``max_px``.
        """
        uv = np.asarray(uv, dtype=np.float64)
        nb, h, w = self.nearest.shape
        x = np.round(uv[:, 0] - self.origin[0]).astype(np.int64)
        y = np.round(uv[:, 1] - self.origin[1]).astype(np.int64)
        inside = (x >= 0) & (x < w) & (y >= 0) & (y < h)
        x, y = np.where(inside, x, 0), np.where(inside, y, 0)
        b = np.mod(np.round(np.mod(line_angle, np.pi) / (np.pi / nb)).astype(np.int64), nb)
        best = np.full(len(uv), -1, np.int64)
        best_d = np.full(len(uv), np.inf)
        for db in (-1, 0, 1):
            idx = self.nearest[(b + db) % nb, y, x]
            has = inside & (idx >= 0)
            d = np.full(len(uv), np.inf)
            d[has] = np.linalg.norm(self.edge_points[idx[has]] - uv[has], axis=1)
            better = d < best_d
            best[better], best_d[better] = idx[better], d[better]
        found = best_d <= max_px
        safe = np.where(found, best, 0)
        return self.edge_points[safe], self.edge_normals[safe], found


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
