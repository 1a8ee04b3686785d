"""Edge-based object pose, the paper's method, as the reproduction baseline.

1. The initial guess ω = [x, y, z, 0, 0, θ] (``coarse``), both θ and θ + π.
2. The sparse cost γ·‖c_R − c_S‖/f_px + (1 − γ)(1 − |⟨a_R, a_S⟩|) between the centroids c and principal
   axes a of the rendered (R) and observed (S) edge pixels (the paper typesets a dot product to maximize;
   1 − |dot| is its minimizing form). Minimized over in-plane x, y and the yaw θ by gradient descent with
   central finite differences, re-rendering at every probe. Depth stays at the initial guess.
3. The dense directional chamfer E_cm(ζ) = Σ_ξ Σ_pixels |EDT(I_S^ξ) − EDT(I_R^ξ(ζ))|, ξ binning the signed
   edge orientation over [−π, π), minimized over all six DoF by gradient descent. The paper used a
   differentiable renderer; here each derivative is a central finite difference over pyrender renders.
   The sum runs over a fixed window around the observed edges, and each EDT is truncated.
Renders are shaded white on black and go through the same Canny as the observation (``render``).

The paper gives no covariance. By default the measurement carries a fixed, configured one (rotated into
the right-perturbation tangent), so that the bench's NEES shows how far that is from the truth; with
``covariance="curvature"`` (the pose becomes a factor) it carries the honest, rank-aware one of the dense
cost's final curvature and the Newton step left (``core.curvature``; 13 renders more), or no pose when
fewer than three directions are observed. Iteration budgets are bounded: every probe costs a render.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from vtloc.frontends.core.curvature import CurvatureResult, CurvatureSettings, curvature_covariance, residual_jacobian
from vtloc.frontends.core.errors import InputError, MeasurementError
from vtloc.frontends.core.measurements import CamPose
from vtloc.frontends.edges.coarse import coarse_poses, principal_axis
from vtloc.frontends.edges.images import EdgeImage, color_edges
from vtloc.frontends.edges.improved import EdgeSolve
from vtloc.frontends.edges.model import EdgeModel
from vtloc.frontends.edges.render import shaded_view

log = logging.getLogger(__name__)

CURVATURE_CORRELATION = 10_000.0


@dataclass(frozen=True)
class PaperSettings:
    gamma: float = 0.5                 # weight of the centroid term in the sparse cost
    sparse_iterations: int = 8
    dense_iterations: int = 6
    n_bins: int = 8                    # signed orientation bins over [−π, π)
    edt_truncate_px: float = 30.0
    fd_rot_rad: float = np.radians(0.5)   # central-difference probe sizes
    fd_trans_px: float = 1.0              # lateral probe in pixels at the current depth
    fd_depth_m: float = 0.002
    line_search_steps: int = 3
    gate_chamfer_px: float = 3.0       # mean observed-to-rendered edge distance for a converged result
    cov_rot_rad: float = np.radians(1.0)     # the fixed covariance the paper's method reports
    cov_lateral_m: float = 0.002
    cov_depth_m: float = 0.005
    covariance: str = "fixed"          # or "curvature": the honest one of the final dense cost (see above)
    # Residuals per independent sample. Neighbouring pixels of a truncated distance transform share their
    # value, and a budget-bounded descent's error is mostly its own bias, not pixel noise: fitted on
    # ``bench edges --methods paper_curvature`` (6 objects x 3 views, seed 1) so that the NEES median is
    # about its 6 degrees of freedom (6.6; at 100 it was 630, at 1,000 63).
    curvature: CurvatureSettings = field(default_factory=lambda: CurvatureSettings(correlation=CURVATURE_CORRELATION))

    def __post_init__(self):
        if self.covariance not in ("fixed", "curvature"):
            raise ValueError(f"covariance: must be 'fixed' or 'curvature', got {self.covariance!r}")


@dataclass
class PaperEdgeSolve(EdgeSolve):
    """``EdgeSolve`` plus, with the curvature covariance, how it was formed (rank, inflated directions)."""

    curvature: CurvatureResult | None = None


class _Renderer:
    """Rendered edge images at a pose, counted."""

    def __init__(self, mesh, K, width, height):
        self.mesh, self.K, self.w, self.h = mesh, K, width, height
        self.count = 0

    def edges(self, T: np.ndarray) -> EdgeImage:
        self.count += 1
        rgb, _ = shaded_view(self.mesh, T, self.K, self.w, self.h)
        return color_edges(rgb)


def _signed_angle(edges: EdgeImage) -> np.ndarray:
    """Signed gradient orientation in [−π, π) (the paper bins ξ over the full circle)."""
    if edges.gx is None:
        return edges.line_angle.astype(np.float64) - np.pi / 2
    return np.arctan2(edges.gy, edges.gx)


def _binned_edts(edges: EdgeImage, window, n_bins: int, truncate: float) -> np.ndarray:
    v0, v1, u0, u1 = window
    out = np.full((n_bins, v1 - v0, u1 - u0), truncate, np.float32)
    if not edges.valid:
        return out
    mask = edges.mask[v0:v1, u0:u1]
    ang = _signed_angle(edges)[v0:v1, u0:u1]
    bins = np.floor((ang + np.pi) / (2 * np.pi / n_bins)).astype(int) % n_bins
    for k in range(n_bins):
        sel = mask & (bins == k)
        if sel.any():
            out[k] = np.minimum(cv2.distanceTransform((~sel).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_5),
                                truncate)
    return out


def _sparse_cost(rendered: EdgeImage, c_s, a_s, gamma: float, f_px: float) -> float:
    if not rendered.valid:
        return np.inf
    uv, _ = rendered.points()
    c_r, phi_r, _ = principal_axis(uv)
    a_r = np.array([np.cos(phi_r), np.sin(phi_r)])
    return float(gamma * np.linalg.norm(c_r - c_s) / f_px + (1 - gamma) * (1 - abs(a_r @ a_s)))


def _perturb(T: np.ndarray, i: int, h: float, up_cam: np.ndarray) -> np.ndarray:
    """T moved along parameter i: 0–2 translation in the camera frame, 3–5 rotation about camera axes,
    with index 5 the yaw about the object's up axis."""
    out = T.copy()
    if i < 3:
        out[i, 3] += h
        return out
    axis = np.eye(3)[i - 3] if i < 5 else up_cam
    R = Rotation.from_rotvec(axis * h).as_matrix()
    out[:3, :3] = R @ T[:3, :3]
    out[:3, 3] = T[:3, 3]   # rotate about the object origin
    return out


def _descend(cost_fn, T: np.ndarray, params: list[int], steps: np.ndarray, iterations: int,
             line_steps: int, up_cam: np.ndarray) -> tuple[np.ndarray, float]:
    """Gradient descent with central differences and a halving line search, in probe-scaled units."""
    cost = cost_fn(T)
    for _ in range(iterations):
        grad = np.zeros(len(params))
        for j, i in enumerate(params):
            grad[j] = (cost_fn(_perturb(T, i, steps[j], up_cam))
                       - cost_fn(_perturb(T, i, -steps[j], up_cam))) / 2.0   # per probe step
        norm = np.linalg.norm(grad)
        if not np.isfinite(norm) or norm < 1e-12:
            break
        direction = -grad / norm
        alpha = 2.0
        improved = False
        for _ in range(line_steps):
            T_try = T
            for j, i in enumerate(params):
                T_try = _perturb(T_try, i, alpha * direction[j] * steps[j], up_cam)
            c = cost_fn(T_try)
            if c < cost:
                T, cost, improved = T_try, c, True
                break
            alpha /= 2.0
        if not improved:
            break
    return T, cost


def solve(edges: EdgeImage, K: np.ndarray, model: EdgeModel, *, depth_m: np.ndarray | None = None,
          up_cam=(0.0, 0.0, -1.0), default_depth_m: float | None = None,
          settings: PaperSettings = PaperSettings(), stamp_ns: int = 0, camera_id: str = "rgbd") -> EdgeSolve:
    """The paper's sparse-then-dense edge alignment from the coarse guess."""
    t0, c0 = time.perf_counter(), time.process_time()
    K = np.asarray(K, dtype=np.float64)

    curvature = None

    def done(pose, renders=0, costs=()):
        return PaperEdgeSolve(pose, (time.perf_counter() - t0) * 1e3, 0, renders, list(costs),
                              (time.process_time() - c0) * 1e3, curvature)

    def invalid(reason):
        log.info("edge pose (paper) failed: %s", reason)
        return CamPose(stamp_ns, camera_id, np.full((4, 4), np.nan), np.full((6, 6), np.nan), float("nan"),
                       0.0, False, "paper", reason)

    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        return done(invalid(f"intrinsics must be a finite 3x3 matrix, got {K.shape}"))
    if not edges.valid:
        return done(invalid(f"edge image invalid: {edges.reason}"))
    h, w = edges.shape
    up = np.asarray(up_cam, dtype=np.float64)
    up = up / np.linalg.norm(up)
    try:
        starts = coarse_poses(edges, K, model, depth_m=depth_m, default_depth_m=default_depth_m, up_cam=up)
    except InputError as exc:
        return done(invalid(str(exc)))
    renderer = _Renderer(model.mesh, K, w, h)
    f_px = 0.5 * (K[0, 0] + K[1, 1])
    uv_s, _ = edges.points()
    c_s, phi_s, _ = principal_axis(uv_s)
    a_s = np.array([np.cos(phi_s), np.sin(phi_s)])

    # Sparse stage over (x, y, θ) from both yaw candidates; keep the better.
    sparse = []
    for T0 in starts:
        z = T0[2, 3]
        steps = np.array([settings.fd_trans_px * z / f_px] * 2 + [settings.fd_rot_rad * 4])
        T, c = _descend(lambda T: _sparse_cost(renderer.edges(T), c_s, a_s, settings.gamma, f_px), T0,
                        [0, 1, 5], steps, settings.sparse_iterations, settings.line_search_steps, up)
        sparse.append((c, T))

    # Dense stage over all six DoF, on a fixed window around the observed edges.
    margin = int(settings.edt_truncate_px)
    v_idx, u_idx = np.nonzero(edges.mask)
    window = (max(0, v_idx.min() - margin), min(h, v_idx.max() + margin + 1),
              max(0, u_idx.min() - margin), min(w, u_idx.max() + margin + 1))
    edt_s = _binned_edts(edges, window, settings.n_bins, settings.edt_truncate_px)

    def dense_cost(T):
        return float(np.abs(edt_s - _binned_edts(renderer.edges(T), window, settings.n_bins,
                                                  settings.edt_truncate_px)).mean())

    # The sparse cost cannot tell θ from θ + π (an axis has no sign): the dense cost picks the start.
    costs = [c for c, _ in sparse]
    T_sparse = min((T for _, T in sparse), key=dense_cost)
    steps = np.array([settings.fd_trans_px * T_sparse[2, 3] / f_px] * 2 + [settings.fd_depth_m]
                     + [settings.fd_rot_rad] * 3)
    T, cost = _descend(dense_cost, T_sparse, [0, 1, 2, 3, 4, 5], steps, settings.dense_iterations,
                       settings.line_search_steps, up)
    costs.append(cost)
    # Quality gate: the mean distance of observed edge pixels to the final rendered edges.
    final = renderer.edges(T)
    if not final.valid:
        return done(invalid("the model renders no edges at the final pose"), renderer.count, costs)
    dt_r = cv2.distanceTransform((~final.mask).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_5)
    chamfer = float(np.median(dt_r[edges.mask]))
    inlier_fraction = float(np.mean(dt_r[edges.mask] <= 3.0))
    if chamfer > settings.gate_chamfer_px:
        pose = invalid(f"median chamfer {chamfer:.1f} px above the {settings.gate_chamfer_px} px gate")
        pose.inlier_fraction = inlier_fraction
        return done(pose, renderer.count, costs)
    if settings.covariance == "curvature":
        def residual(T_probe):
            return edt_s - _binned_edts(renderer.edges(T_probe), window, settings.n_bins, settings.edt_truncate_px)

        r, J = residual_jacobian(residual, T, settings.curvature)
        curvature = curvature_covariance(r, J, model_radius_m(model), settings.curvature)
        if curvature.cov is None:
            pose = invalid(f"no honest covariance: {curvature.reason}")
            pose.inlier_fraction = inlier_fraction
            return done(pose, renderer.count, costs)
        cov = curvature.cov
    else:
        cov = fixed_covariance(T, settings)
    try:
        pose = CamPose(stamp_ns, camera_id, T, 0.5 * (cov + cov.T), cost, inlier_fraction, True, "paper")
    except MeasurementError as exc:
        pose = invalid(f"non-finite result: {exc}")
    return done(pose, renderer.count, costs)


def fixed_covariance(cam_T_obj: np.ndarray, settings: PaperSettings = PaperSettings()) -> np.ndarray:
    """The fixed covariance the paper's method reports (camera-frame σ), in the object's right tangent."""
    cov_cam = np.diag([settings.cov_rot_rad**2] * 3 + [settings.cov_lateral_m**2] * 2 + [settings.cov_depth_m**2])
    R = np.asarray(cam_T_obj, dtype=np.float64)[:3, :3]
    rot = np.zeros((6, 6))
    rot[:3, :3] = R.T
    rot[3:, 3:] = R.T
    cov = rot @ cov_cam @ rot.T   # camera-frame axes → the object-frame right tangent
    return 0.5 * (cov + cov.T)


def model_radius_m(model: EdgeModel) -> float:
    """Half the mesh's bounding-box diagonal: the lever that makes a turn comparable to a shift."""
    extents = np.asarray(model.mesh.bounding_box.extents, dtype=np.float64)
    return max(0.5 * float(np.linalg.norm(extents)), 1e-3)


def estimate_pose(edges: EdgeImage, K: np.ndarray, model: EdgeModel, **kwargs) -> CamPose:
    """``solve(...)`` returning only the measurement."""
    return solve(edges, K, model, **kwargs).pose

