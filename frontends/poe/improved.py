"""vtloc's point of expansion: derotate the flow, then intersect the flow lines robustly.

The flow is measured where it is used: a grid of points 20 px apart (about 700 at 640×480) tracked by
pyramidal Lucas-Kanade (``flow.track_points``), where DIS's dense field sampled every 6 px gave 7,800
points with errors correlated over tens of pixels. DIS was 40 of a pair's 56 ms of CPU; the tracked grid
takes the pair to about 12 ms, with ``vtloc bench poe``'s improved figures within 6 % of DIS's and the
headings' errors and NEES on simulated descents unchanged.

Rotation, not the fitting method, limits the POE: a 0.3° wrist jitter moves every pixel by ~2.4 px, more
than the expansion flow of a few millimetres of travel. So the inter-frame rotation ``cam1_R_cam0`` is
removed first. It is either supplied (the estimator's) or taken from a RANSAC homography fitted to a flow
subsample and decomposed with ``cv2.decomposeHomographyMat``, keeping the solution whose plane normal
matches the known table normal in the camera frame, then refined with that normal held fixed (the scene
is close to planar; off-plane parts only add parallax along epipolar lines, which the line fit
tolerates).

Derotated flow lines all pass through the POE e. Each line gives a residual, the flow component
perpendicular to the ray from e; with pure expansion its noise is the flow noise, whatever the distance
to e. e minimizes a Cauchy loss of those residuals by IRLS; its 2×2 covariance is σ̂²(AᵀWA)⁻¹, inflated
for the spatial correlation of the flow errors.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import cv2
import numpy as np

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.core.measurements import Heading
from vtloc.frontends.poe.flow import FlowConfig, dense_flow, to_gray, track_points

log = logging.getLogger(__name__)

METHOD = "improved"


def _tracked_grid() -> FlowConfig:
    return FlowConfig(algorithm="lk")


@dataclass(frozen=True)
class ImprovedPOEConfig:
    # LK at the grid points; "dis" samples DIS's dense flow there instead (with grid_step_px 6 and
    # flow_correlation_px 48, the estimator as it was)
    flow: FlowConfig = field(default_factory=_tracked_grid)
    grid_step_px: int = 20               # flow samples for the homography and the line fit ...
    min_grid_points: int = 300           # ... closer where a small image would get fewer
    border_px: int = 12                  # flow near the border is unreliable
    ransac_reproj_px: float = 0.5
    irls_iterations: int = 20
    min_points: int = 40
    min_texture_std: float = 2.0         # gray-level std below which a frame is "blank"
    min_motion_px: float = 0.02          # median derotated flow below this is "no motion"
    # Flow errors act as if correlated over about this length: fitted so that the NEES of headings 2 cm
    # apart on simulated descents is what it was with DIS's dense flow (median 2.9; DIS's fit was 48 px)
    flow_correlation_px: float = 60.0
    cov_floor_px2: float = 0.25

    def __post_init__(self):
        if self.grid_step_px < 1 or self.border_px < 0 or self.irls_iterations < 1 or self.min_grid_points < 1:
            raise ValueError("grid_step_px/border_px/irls_iterations/min_grid_points: must be positive")


@dataclass
class PairMotion:
    """What one frame pair yields; ``poe_px`` is NaN and ``reason`` set when it fails."""

    poe_px: np.ndarray
    cov_px2: np.ndarray
    cam1_R_cam0: np.ndarray | None = None
    homography: np.ndarray | None = None     # pixel homography of the table plane, frame 0 → frame 1
    inlier_fraction: float = 0.0
    flow_sigma_px: float = float("nan")
    reason: str = ""

    @property
    def valid(self) -> bool:
        return not self.reason

    @classmethod
    def failed(cls, reason: str, **kwargs) -> PairMotion:
        return cls(np.full(2, np.nan), np.full((2, 2), np.nan), reason=reason, **kwargs)


def _undistort(points: np.ndarray, K: np.ndarray, dist: np.ndarray | None) -> np.ndarray:
    if dist is None or not np.any(dist):
        return points
    out = cv2.undistortPoints(points.reshape(-1, 1, 2).astype(np.float64), K, dist, P=K)
    return out.reshape(-1, 2)


def grid_points(shape_hw, step: int, border: int) -> np.ndarray:
    """Pixel centres of a regular grid inside the border (N×2, float64)."""
    h, w = shape_hw[:2]
    vs, us = np.mgrid[border:h - border:step, border:w - border:step]
    return np.column_stack([us.ravel(), vs.ravel()]).astype(np.float64)


def grid_step(shape_hw, config: ImprovedPOEConfig) -> int:
    """The grid spacing for an image: ``grid_step_px``, or closer so that the grid holds ``min_grid_points``."""
    h, w = shape_hw[:2]
    inner = max(1, (h - 2 * config.border_px) * (w - 2 * config.border_px))
    return int(max(2, min(config.grid_step_px, np.sqrt(inner / max(1, config.min_grid_points)))))


def grid_correspondences(flow: np.ndarray, step: int, border: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel centres on a regular grid and where the flow sends them (N×2 each)."""
    h, w = flow.shape[:2]
    vs, us = np.mgrid[border:h - border:step, border:w - border:step]
    p0 = np.column_stack([us.ravel(), vs.ravel()]).astype(np.float64)
    f = flow[border:h - border:step, border:w - border:step].reshape(-1, 2).astype(np.float64)   # a view, no gather
    keep = np.all(np.isfinite(f), axis=1)
    if keep.all():
        return p0, p0 + f
    return p0[keep], p0[keep] + f[keep]


def plane_normal_away(normal_cam0) -> np.ndarray:
    """The unit plane normal pointing away from the camera (n_z > 0 for a plane in front), so that the
    plane is nᵀX = d with d > 0 and u = t/d has a fixed sign; table "up" in a down-looking camera is
    (0, 0, −1) and flips here."""
    n = np.asarray(normal_cam0, dtype=np.float64)
    n = n / np.linalg.norm(n)
    return -n if n[2] < 0 else n


def rotation_from_homography(H: np.ndarray, K: np.ndarray, normal_cam0: np.ndarray):
    """``cam1_R_cam0`` and u = t/d from a pixel homography of a plane whose normal in camera 0 is known.

    Returns (R, u, |cos|) with |cos| the agreement between the chosen solution's normal and the known one.
    Solutions come in pairs (R, t, n) and (R, −t, −n) sharing R; u is signed to go with the known normal.
    """
    _, rotations, translations, normals = cv2.decomposeHomographyMat(H, K)
    n_ref = plane_normal_away(normal_cam0)
    dots = [float(np.ravel(n) @ n_ref) for n in normals]
    best = int(np.argmax(np.abs(dots)))
    u = np.ravel(translations[best]) * np.sign(dots[best])
    return np.asarray(rotations[best], dtype=np.float64), u, abs(dots[best])


def known_normal_projection(x0: np.ndarray, K: np.ndarray, n: np.ndarray, R: np.ndarray, u: np.ndarray):
    """Frame-1 pixels of the normalized frame-0 rays ``x0`` (N×3) under H = K (R + u nᵀ), flattened as
    [x₀, y₀, x₁, ...], and their analytic Jacobian (2N×6) for R → exp(δθ) R, u → u + δu."""
    return _projection(x0, x0 @ n, K, R, u)


def _projection(x0: np.ndarray, s: np.ndarray, K: np.ndarray, R: np.ndarray, u: np.ndarray):
    """``known_normal_projection`` with s = nᵀ x0 given (it does not change between iterations)."""
    b = x0 @ R.T                                     # R x0 per ray
    ph = (b + s[:, None] * u) @ K.T
    inv_w = 1.0 / ph[:, 2]
    pix = ph[:, :2] * inv_w[:, None]
    # Row k of d pixel/d a is r_k = (K_k − pixel_k K_2) / w; with da = −[b]× δθ + s δu its δθ part is
    # r_k · (δθ × b) = (b × r_k) · δθ, and its δu part s r_k. The cross product is spelled out: numpy's
    # general one costs more than the rest of the Jacobian.
    J = np.empty((len(x0), 2, 6))
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    for k in (0, 1):
        r_k = (K[k] - pix[:, k:k + 1] * K[2]) * inv_w[:, None]
        r0, r1, r2 = r_k[:, 0], r_k[:, 1], r_k[:, 2]
        Jk = J[:, k]
        Jk[:, 0] = b1 * r2 - b2 * r1
        Jk[:, 1] = b2 * r0 - b0 * r2
        Jk[:, 2] = b0 * r1 - b1 * r0
        Jk[:, 3:] = r_k * s[:, None]
    return pix.ravel(), J.reshape(-1, 6)


def refine_with_known_normal(p0: np.ndarray, p1: np.ndarray, K: np.ndarray, normal_cam0: np.ndarray,
                             R0: np.ndarray, u0: np.ndarray, iterations: int = 8, max_points: int = 3000):
    """Refit H = K (R + u nᵀ) K⁻¹ with the table normal n held fixed (6 unknowns instead of 8).

    A free homography lets its normal absorb flow noise, and the small-baseline coupling between a tilt
    of R and a lateral u then throws the POE tens of pixels off; fixing n removes that freedom (in this
    module's tests the rotation error fell from ~0.025° to ~0.003° per 3 mm pair). Gauss-Newton with
    Cauchy IRLS weights against off-plane points, on the analytic Jacobian of
    ``known_normal_projection``. Returns (R, u, Σ) with Σ the 6×6 covariance of the update [δθ, δu]
    (unit flow noise, to be scaled by the caller), and the robust residual σ̂ in px.
    """
    n = plane_normal_away(normal_cam0)
    if len(p0) > max_points:
        idx = np.linspace(0, len(p0) - 1, max_points).astype(int)
        p0, p1 = p0[idx], p1[idx]
    x0 = np.column_stack([p0, np.ones(len(p0))]) @ np.linalg.inv(K).T
    s = x0 @ n
    target = p1.ravel()

    R, u = np.asarray(R0, dtype=np.float64), np.asarray(u0, dtype=np.float64).copy()
    sigma, JtWJ = 1.0, np.eye(6)
    for _ in range(iterations):
        pred, J = _projection(x0, s, K, R, u)
        r = pred - target
        sigma = max(1.4826 * _median(np.abs(r)), 1e-4)
        w = 1.0 / (1.0 + (r / (2.385 * sigma)) ** 2)
        Jw = J * w[:, None]
        JtWJ = Jw.T @ J
        delta = -np.linalg.solve(JtWJ + 1e-9 * np.eye(6), Jw.T @ r)
        R = _exp_so3(delta[:3]) @ R
        u = u + delta[3:]
        # IRLS converges linearly (about 4x per step); a step of 1e-7 moves the POE by ~1e-3 px
        if np.linalg.norm(delta) < 1e-7:
            break
    return R, u, np.linalg.inv(JtWJ + 1e-12 * np.eye(6)), sigma, len(p0)


def _median(a: np.ndarray) -> float:
    """``np.median`` of a 1-D float array, exactly, without its generic overhead (it runs ~20 times a pair)."""
    n = len(a)
    k = n // 2
    if n % 2:
        return float(np.partition(a, k)[k])
    part = np.partition(a, (k - 1, k))
    return float((part[k - 1] + part[k]) / 2)


def _exp_so3(w: np.ndarray) -> np.ndarray:
    """The rotation matrix of rotation vector ``w`` (Rodrigues), without scipy's per-call overhead."""
    theta = float(np.sqrt(w @ w))
    if theta < 1e-12:
        return np.eye(3)
    k = w / theta
    Kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(theta) * Kx + (1.0 - np.cos(theta)) * (Kx @ Kx)


def _model_poe_covariance(K: np.ndarray, R: np.ndarray, u: np.ndarray, cov_q: np.ndarray) -> np.ndarray:
    """Covariance of the POE implied by the (R, u) fit: e = π(K · (−Rᵀu)), propagated numerically."""
    from scipy.spatial.transform import Rotation

    def poe(q):
        Rq = Rotation.from_rotvec(q[:3]).as_matrix() @ R
        p = K @ (-Rq.T @ (u + q[3:]))
        return p[:2] / p[2]

    base = poe(np.zeros(6))
    J = np.empty((2, 6))
    for k in range(6):
        dq = np.zeros(6)
        dq[k] = 1e-7
        J[:, k] = (poe(dq) - base) / 1e-7
    cov = J @ cov_q @ J.T
    return 0.5 * (cov + cov.T)


def derotate(points1: np.ndarray, K: np.ndarray, cam1_R_cam0: np.ndarray) -> np.ndarray:
    """Move frame-1 pixels to where they would be without the rotation: K R⁻¹ K⁻¹ p."""
    M = K @ np.asarray(cam1_R_cam0).T @ np.linalg.inv(K)
    ph = np.column_stack([points1, np.ones(len(points1))]) @ M.T
    return ph[:, :2] / ph[:, 2:3]


def intersect_flow_lines(p0: np.ndarray, p1: np.ndarray, iterations: int = 20,
                         correlation_inflation: float = 1.0, cov_floor_px2: float = 0.25):
    """Cauchy-IRLS intersection of the lines p0→p1. Returns (e, cov 2×2, inlier fraction, σ̂ px).

    The residual of a line is its flow component perpendicular to the ray from e,
    r = n·(e − p0)·|g|/|e − p0|, so that a line's weight does not depend on how far it is from e.
    """
    g = p1 - p0
    mag = np.hypot(g[:, 0], g[:, 1])
    keep = mag > 1e-6
    p0, g, mag = p0[keep], g[keep], mag[keep]
    if len(p0) < 3:
        return None
    nx, ny = -g[:, 1] / mag, g[:, 0] / mag               # unit line normals
    px, py = p0[:, 0], p0[:, 1]
    offsets = nx * px + ny * py                          # n·p0
    # the 2×2 normal equations as weighted sums of these products (one dot product each per solve)
    products = np.stack([nx * nx, nx * ny, ny * ny, nx * offsets, ny * offsets])

    def solve(weights):
        a, b, c, bx, by = products @ weights
        A = np.array([[a, b], [b, c]])
        half_gap = np.hypot(0.5 * (a - c), b)           # A is symmetric PSD: cond = λmax / λmin
        lo, hi = 0.5 * (a + c) - half_gap, 0.5 * (a + c) + half_gap
        if not lo > 0 or hi / lo > 1e12:
            return None, A
        det = a * c - b * b
        return np.array([(c * bx - b * by) / det, (a * by - b * bx) / det]), A

    e, _ = solve(mag**2)                                 # first guess: weight long flow
    if e is None:
        return None
    sigma = 1.0
    robust = np.ones(len(p0))
    for _ in range(iterations):
        dist = np.maximum(np.hypot(e[0] - px, e[1] - py), 1.0)
        scale = mag / dist                               # converts line distance to flow px
        r = (nx * e[0] + ny * e[1] - offsets) * scale
        sigma = max(1.4826 * _median(np.abs(r)), 1e-4)
        c = 2.385 * sigma                                # Cauchy's 95 %-efficiency constant
        robust = 1.0 / (1.0 + (r / c) ** 2)
        e_new, _ = solve(robust * scale**2)
        if e_new is None:
            return None
        converged = np.linalg.norm(e_new - e) < 1e-4
        e = e_new
        if converged:
            break
    dist = np.maximum(np.hypot(e[0] - px, e[1] - py), 1.0)
    scale = mag / dist
    _, A = solve(robust * scale**2)
    cov = sigma**2 * np.linalg.inv(A) * correlation_inflation
    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    cov = (vecs * np.maximum(vals, cov_floor_px2)) @ vecs.T
    inliers = float(np.mean(robust > 0.5))
    return e, 0.5 * (cov + cov.T), inliers, sigma


def _plane_normal_from_depth(depth_m: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Least-squares plane normal (camera frame) through the back-projected finite depth pixels."""
    d = np.asarray(depth_m, dtype=np.float64)
    vs, us = np.nonzero(np.isfinite(d) & (d > 0))
    if len(vs) < 100:
        raise InputError(f"depth map unusable: only {len(vs)} finite pixels")
    idx = np.linspace(0, len(vs) - 1, min(len(vs), 5000)).astype(int)
    z = d[vs[idx], us[idx]]
    pts = np.column_stack([(us[idx] - K[0, 2]) * z / K[0, 0], (vs[idx] - K[1, 2]) * z / K[1, 1], z])
    centred = pts - pts.mean(axis=0)
    normal = np.linalg.svd(centred, full_matrices=False)[2][-1]
    return normal


def pair_motion(image0: np.ndarray, image1: np.ndarray, K: np.ndarray, *,
                table_normal_cam0=None, cam1_R_cam0=None, dist_coeffs=None, depth0_m=None,
                config: ImprovedPOEConfig = ImprovedPOEConfig()) -> PairMotion:
    """Derotated POE of one frame pair, with the plane homography for chaining. Never raises on bad input."""
    K = np.asarray(K, dtype=np.float64)
    try:
        g0, g1 = to_gray(image0, "image0"), to_gray(image1, "image1")
        if g0.shape != g1.shape:
            return PairMotion.failed(f"frame sizes differ: {g0.shape} vs {g1.shape}")
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            return PairMotion.failed(f"intrinsics not a finite 3x3 matrix: {K.tolist()}")
        for name, g in (("image0", g0), ("image1", g1)):
            std = float(cv2.meanStdDev(g)[1][0, 0])      # numpy's std costs 10× more
            if std < config.min_texture_std:
                return PairMotion.failed(f"{name} is blank (gray std {std:.2f}, e.g. all black)")
        if depth0_m is not None and table_normal_cam0 is None:
            table_normal_cam0 = _plane_normal_from_depth(depth0_m, K)
        step = grid_step(g0.shape, config)
        if config.flow.algorithm == "lk":
            p0, p1 = track_points(g0, g1, grid_points(g0.shape, step, config.border_px), config.flow)
        else:
            p0, p1 = grid_correspondences(dense_flow(g0, g1, config.flow), step, config.border_px)
    except InputError as exc:
        return PairMotion.failed(str(exc))

    if len(p0) < config.min_points:
        return PairMotion.failed(f"too few flow samples ({len(p0)}) for a {g0.shape} image")
    dist = None if dist_coeffs is None else np.asarray(dist_coeffs, dtype=np.float64)
    p0, p1 = _undistort(p0, K, dist), _undistort(p1, K, dist)

    # RANSAC draws from OpenCV's per-thread generator: seed it so that a frame pair gives the same
    # heading online, in a worker thread, and in replay.
    cv2.setRNGSeed(0)
    H, mask = cv2.findHomography(p0, p1, cv2.RANSAC, config.ransac_reproj_px, maxIters=500, confidence=0.995)
    inlier_fraction = float(mask.mean()) if mask is not None else 0.0
    if cam1_R_cam0 is None:
        if H is None or not np.all(np.isfinite(H)):
            return PairMotion.failed("no homography could be fitted to the flow")
        normal = np.array([0.0, 0.0, 1.0]) if table_normal_cam0 is None else np.asarray(table_normal_cam0)
        R, u, agreement = rotation_from_homography(H, K, normal)
        if agreement < 0.5:
            log.debug("homography normal disagrees with the table normal (|cos| = %.2f)", agreement)
        inl = mask.ravel().astype(bool)
        if inl.sum() < config.min_points:
            return PairMotion.failed(f"too few homography inliers ({inl.sum()} of {len(inl)})")
        try:
            R, u, cov_q, sigma_h, n_used = refine_with_known_normal(p0[inl], p1[inl], K, normal, R, u)
        except np.linalg.LinAlgError as exc:
            return PairMotion.failed(f"known-normal homography refit failed: {exc}")
        spacing = step * np.sqrt(max(inl.sum(), 1) / n_used)
        inflation = max(1.0, (config.flow_correlation_px / spacing) ** 2)
        model_cov = _model_poe_covariance(K, R, u, cov_q * sigma_h**2 * inflation)
    else:
        R = np.asarray(cam1_R_cam0, dtype=np.float64)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            return PairMotion.failed(f"supplied rotation is not a finite 3x3 matrix: {R.tolist()}")
        model_cov = np.zeros((2, 2))  # the supplier's rotation uncertainty is not known here

    p1_derotated = derotate(p1, K, R)
    motion = _median(np.linalg.norm(p1_derotated - p0, axis=1))
    if motion < config.min_motion_px:
        return PairMotion.failed(f"no motion: median derotated flow {motion:.4f} px", cam1_R_cam0=R, homography=H)
    inflation = max(1.0, (config.flow_correlation_px / step) ** 2)
    fit = intersect_flow_lines(p0, p1_derotated, config.irls_iterations, inflation, config.cov_floor_px2)
    if fit is None:
        return PairMotion.failed("flow lines do not intersect (degenerate fit)", cam1_R_cam0=R, homography=H)
    e, cov, _, sigma = fit
    cov = cov + model_cov        # the rotation's uncertainty dominates at short baselines
    if not np.all(np.isfinite(e)) or not np.all(np.isfinite(cov)):
        return PairMotion.failed("flow-line intersection is not finite", cam1_R_cam0=R, homography=H)
    return PairMotion(e, cov, R, H, inlier_fraction, sigma)


def estimate_poe_improved(image0: np.ndarray, image1: np.ndarray, K: np.ndarray, *, stamp0_ns: int,
                          stamp1_ns: int, camera_id: str, table_normal_cam0=None, cam1_R_cam0=None,
                          dist_coeffs=None, depth0_m=None,
                          config: ImprovedPOEConfig = ImprovedPOEConfig()) -> Heading:
    """The improved POE of a frame pair as a ``Heading`` (invalid with a reason on bad input)."""
    if stamp1_ns <= stamp0_ns:
        return Heading.invalid(stamp0_ns, stamp1_ns, camera_id, METHOD,
                               f"stamp1_ns {stamp1_ns} does not follow stamp0_ns {stamp0_ns}")
    m = pair_motion(image0, image1, K, table_normal_cam0=table_normal_cam0, cam1_R_cam0=cam1_R_cam0,
                    dist_coeffs=dist_coeffs, depth0_m=depth0_m, config=config)
    if not m.valid:
        return Heading.invalid(stamp0_ns, stamp1_ns, camera_id, METHOD, m.reason)
    return Heading(stamp0_ns, stamp1_ns, camera_id, m.poe_px, m.cov_px2, True, METHOD)
