"""The paper's point-of-expansion estimator, Algorithm 1 of Chaudhury et al., faithfully.

Per camera, on consecutive frames:
1. dense flow (d_x, d_y) (``flow.paper_flow_config``: contrib sparse-to-dense LK when installed, else DIS);
2. d = d_x² + d_y² and θ = atan2(d_y, d_x); d normalized to 8 bits and histogram-equalized;
3. overlapping tiles, kept when their θ histogram is close to uniform (flow leaves the POE in every
   direction); one random tile is added when tracking is bad (no tile passes);
4. a least-squares paraboloid fit of d in each kept tile; the k best fits; each fit's minimum pixel;
5. the POE is the candidate with the most uniform θ histogram around it.

Uniformity is the normalized entropy of the θ histogram (1 = uniform). The paper gives no covariance;
here it is the spread of the k candidates, floored at a quarter tile. Tiles may be fitted by n workers.

The flow is not derotated, so a rotation ω between the frames moves the POE by about f·ω·Z/Δz pixels
(Z the range, Δz the travel along the optical axis): a 0.35° wrist jitter over 2 cm at 0.5 m is 90 px,
the spread the paper's own POE table shows. The candidates' spread does not see that, so before a POE
becomes a heading factor ``with_rotation_noise`` adds it for the rotation the factor does not model.
"""

from __future__ import annotations

import logging
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import cv2
import numpy as np

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.core.measurements import Heading
from vtloc.frontends.poe.flow import FlowConfig, dense_flow, paper_flow_config, to_gray

log = logging.getLogger(__name__)

METHOD = "paper"


@dataclass(frozen=True)
class PaperPOEConfig:
    flow: FlowConfig = field(default_factory=paper_flow_config)
    tile_px: int = 96
    stride_px: int = 48                  # tiles overlap by half
    angle_bins: int = 8
    # Normalized entropy a tile's θ histogram needs to be kept (the paper gives no number). On the half-tile
    # grid the POE can sit a quarter tile off every tile's centre, which caps the best tile near 0.85; at 0.9
    # no tile passed in many pairs, the random tile stood in and its minimum landed anywhere (10 cm spans:
    # std 31 -> 67 px in y over two descents).
    min_uniformity: float = 0.8
    k_best: int = 5
    min_flow_px: float = 0.02            # flow below this is not counted as tracked motion
    min_texture_std: float = 2.0
    workers: int = 1
    seed: int = 0

    def __post_init__(self):
        if self.tile_px < 8 or not 0 < self.stride_px <= self.tile_px:
            raise ValueError(f"tile_px/stride_px: need tile_px >= 8 and 0 < stride <= tile, got "
                             f"{self.tile_px}/{self.stride_px}")
        if self.k_best < 1 or self.workers < 1 or self.angle_bins < 2:
            raise ValueError("k_best/workers/angle_bins: must be positive (angle_bins >= 2)")


def uniformity(theta: np.ndarray, bins: int) -> float:
    """Normalized entropy of the angle histogram: 1 for flow in all directions, 0 for one direction."""
    if theta.size == 0:
        return 0.0
    hist, _ = np.histogram(theta, bins=bins, range=(-np.pi, np.pi))
    p = hist[hist > 0] / theta.size
    return float(-(p * np.log(p)).sum() / np.log(bins))


def uniformity_from_counts(hist: np.ndarray) -> float:
    """``uniformity`` from an angle histogram's counts."""
    total = hist.sum()
    if total <= 0:
        return 0.0
    p = hist[hist > 0] / total
    return float(-(p * np.log(p)).sum() / np.log(len(hist)))


class AngleHistograms:
    """θ histograms of any axis-aligned box in O(bins), from one integral image per angle bin."""

    def __init__(self, theta: np.ndarray, counted: np.ndarray, bins: int):
        idx = np.clip(((theta + np.pi) / (2 * np.pi) * bins).astype(int), 0, bins - 1)
        onehot = (idx[..., None] == np.arange(bins)) & counted[..., None]
        self.integral = np.zeros((theta.shape[0] + 1, theta.shape[1] + 1, bins), np.int64)
        self.integral[1:, 1:] = onehot.cumsum(axis=0).cumsum(axis=1)

    def box(self, u0: int, v0: int, u1: int, v1: int) -> np.ndarray:
        """Counts per bin over rows v0..v1-1 and columns u0..u1-1 (clipped to the image)."""
        h, w = self.integral.shape[0] - 1, self.integral.shape[1] - 1
        u0, u1, v0, v1 = max(u0, 0), min(u1, w), max(v0, 0), min(v1, h)
        s = self.integral
        return s[v1, u1] - s[v0, u1] - s[v1, u0] + s[v0, u0]


def equalized_magnitude(flow: np.ndarray) -> np.ndarray:
    """d = d_x² + d_y², normalized to [0, 255] and histogram-equalized, as float in [0, 1]."""
    d = flow[..., 0].astype(np.float64) ** 2 + flow[..., 1].astype(np.float64) ** 2
    span = d.max() - d.min()
    d8 = np.zeros(d.shape, np.uint8) if span <= 0 else ((d - d.min()) / span * 255).astype(np.uint8)
    return cv2.equalizeHist(d8).astype(np.float64) / 255.0


def fit_paraboloid(d_tile: np.ndarray, u0: int, v0: int):
    """Least-squares z = a x² + b xy + c y² + p x + q y + r on a tile; (rms, min pixel (u, v)) or None.

    Coordinates are centred and scaled to the tile for conditioning. A fit without a minimum (Hessian
    not positive definite) returns None: such a tile has no bowl of low flow.
    """
    h, w = d_tile.shape
    ys, xs = np.mgrid[0:h, 0:w]
    sx, sy = (w - 1) / 2, (h - 1) / 2
    x = (xs.ravel() - sx) / max(sx, 1)
    y = (ys.ravel() - sy) / max(sy, 1)
    A = np.column_stack([x * x, x * y, y * y, x, y, np.ones_like(x)])
    z = d_tile.ravel()
    coef, *_ = np.linalg.lstsq(A, z, rcond=None)
    a, b, c, p, q, _ = coef
    hess = np.array([[2 * a, b], [b, 2 * c]])
    if np.linalg.det(hess) <= 0 or a <= 0:
        return None
    xm, ym = np.linalg.solve(hess, [-p, -q])
    rms = float(np.sqrt(np.mean((A @ coef - z) ** 2)))
    return rms, np.array([u0 + sx + xm * max(sx, 1), v0 + sy + ym * max(sy, 1)])


def tile_origins(height: int, width: int, tile: int, stride: int) -> list[tuple[int, int]]:
    us = range(0, max(width - tile, 0) + 1, stride)
    vs = range(0, max(height - tile, 0) + 1, stride)
    return [(u, v) for v in vs for u in us]


def _validate_pair(image0, image1, min_std: float):
    g0, g1 = to_gray(image0, "image0"), to_gray(image1, "image1")
    if g0.shape != g1.shape:
        raise InputError(f"frame sizes differ: {g0.shape} vs {g1.shape}")
    for name, g in (("image0", g0), ("image1", g1)):
        if float(g.std()) < min_std:
            raise InputError(f"{name} is blank (gray std {g.std():.2f}, e.g. all black)")
    return g0, g1


def paper_poe_from_flow(flow: np.ndarray, config: PaperPOEConfig = PaperPOEConfig(), rng=None):
    """Algorithm 1 steps 2–5 on a flow field: (poe_px, cov_px2, reason); reason is "" on success."""
    rng = np.random.default_rng(config.seed) if rng is None else rng
    h, w = flow.shape[:2]
    mag = np.hypot(flow[..., 0], flow[..., 1])
    if float(np.median(mag)) < config.min_flow_px:
        return None, None, f"no motion: median flow {np.median(mag):.4f} px"
    theta = np.arctan2(flow[..., 1], flow[..., 0])
    moving = mag >= config.min_flow_px
    d = equalized_magnitude(flow)
    tile, bins = config.tile_px, config.angle_bins
    hists = AngleHistograms(theta, moving, bins)
    origins = tile_origins(h, w, tile, config.stride_px)
    kept = [(u, v) for u, v in origins
            if uniformity_from_counts(hists.box(u, v, u + tile, v + tile)) >= config.min_uniformity]
    if not kept:                          # tracking is bad: the paper adds one random tile
        kept = [origins[int(rng.integers(len(origins)))]]

    def fit(origin):
        u, v = origin
        return fit_paraboloid(d[v:v + tile, u:u + tile], u, v)

    if config.workers > 1:
        with ThreadPoolExecutor(max_workers=config.workers) as pool:
            fits = list(pool.map(fit, kept))
    else:
        fits = [fit(o) for o in kept]
    fits = [f for f in fits if f is not None and np.all(np.isfinite(f[1]))]
    if not fits:
        return None, None, f"no paraboloid minimum in any of {len(kept)} kept tiles"
    fits.sort(key=lambda f: f[0])
    candidates = np.array([np.clip(f[1], [0, 0], [w - 1, h - 1]) for f in fits[:config.k_best]])

    half = tile // 2
    scores = []
    for cu, cv in candidates:
        u0, v0 = round(cu) - half, round(cv) - half          # centred; the box clips at the border
        scores.append(uniformity_from_counts(hists.box(u0, v0, u0 + tile, v0 + tile)))
    poe = candidates[int(np.argmax(scores))]
    floor = (tile / 4.0) ** 2
    spread = np.cov(candidates.T) if len(candidates) > 1 else np.zeros((2, 2))
    vals, vecs = np.linalg.eigh(0.5 * (spread + spread.T))
    cov = (vecs * np.maximum(vals, floor)) @ vecs.T
    return poe, 0.5 * (cov + cov.T), ""


def with_rotation_noise(heading: Heading, f_px: float, range_m: float, axial_travel_m: float,
                        rotation_sigma_rad: float, image_size_px: tuple[int, int]) -> Heading:
    """``heading`` with the POE shift of an unmodelled inter-frame rotation (σ ``rotation_sigma_rad`` per
    axis) added to its covariance: σ_px = f·σ·Z/Δz on both axes. Invalid, with the reason, when that σ
    exceeds the image's diagonal (the heading could lie anywhere in the image) or the geometry is not
    that of an approach (Δz or Z not positive)."""
    if not heading.valid:
        return heading
    for name, value in (("f_px", f_px), ("rotation_sigma_rad", rotation_sigma_rad)):
        if not np.isfinite(value) or value < 0:
            raise ValueError(f"{name}: must be a finite number, 0 or more, got {value}")
    if not (np.isfinite(range_m) and range_m > 0 and np.isfinite(axial_travel_m) and axial_travel_m > 0):
        return Heading.invalid(heading.stamp0_ns, heading.stamp1_ns, heading.camera_id, METHOD,
                               f"no approach to weigh the rotation against (range {range_m:.3g} m, travel along "
                               f"the axis {axial_travel_m:.3g} m)")
    sigma_px = f_px * rotation_sigma_rad * range_m / axial_travel_m
    diagonal = float(np.hypot(*image_size_px))
    if sigma_px > diagonal:
        return Heading.invalid(heading.stamp0_ns, heading.stamp1_ns, heading.camera_id, METHOD,
                               f"the unmodelled rotation moves the POE by ±{sigma_px:.0f} px, more than the "
                               f"image's {diagonal:.0f} px diagonal")
    cov = heading.cov_px2 + sigma_px**2 * np.eye(2)
    return Heading(heading.stamp0_ns, heading.stamp1_ns, heading.camera_id, heading.poe_px, cov, True, METHOD)


def estimate_poe_paper(image0: np.ndarray, image1: np.ndarray, *, stamp0_ns: int, stamp1_ns: int,
                       camera_id: str, config: PaperPOEConfig = PaperPOEConfig(), rng=None) -> Heading:
    """The paper's POE of a frame pair as a ``Heading`` (invalid with a reason on bad input)."""
    if stamp1_ns <= stamp0_ns:
        return Heading.invalid(stamp0_ns, stamp1_ns, camera_id, METHOD,
                               f"stamp1_ns {stamp1_ns} does not follow stamp0_ns {stamp0_ns}")
    try:
        g0, g1 = _validate_pair(image0, image1, config.min_texture_std)
        flow = dense_flow(g0, g1, config.flow)
    except InputError as exc:
        return Heading.invalid(stamp0_ns, stamp1_ns, camera_id, METHOD, str(exc))
    if rng is None:   # the "random tile" must differ between pairs, yet be reproducible
        rng = np.random.default_rng((config.seed, stamp0_ns % 2**63))
    poe, cov, reason = paper_poe_from_flow(flow, config, rng)
    if reason:
        return Heading.invalid(stamp0_ns, stamp1_ns, camera_id, METHOD, reason)
    return Heading(stamp0_ns, stamp1_ns, camera_id, poe, cov, True, METHOD)
