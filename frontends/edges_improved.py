"""Edge-based object pose, vtloc's improved form (DESIGN §5.3): model edges against a distance tensor.

Two stages, both Levenberg-Marquardt with step acceptance, over a right perturbation cam_T_obj·Exp(ξ),
ξ = [ω, v]:
1. Basin stage: for each visible model edge sample the residual is the observed-edge distance read
   (bilinearly) from the orientation-binned, truncated distance tensor at the sample's projection, for its
   projected orientation, under a Huber loss. The Jacobian is analytic, J = ∇D · ∂u/∂ξ, the tensor's
   spatial gradient times the pinhole projection derivative
       ∂p_cam/∂ξ = [−R [p_obj]×, R],   ∂u/∂p_cam = [[fx/z, 0, −fx x/z²], [0, fy/z, −fy y/z²]]
   (the point interaction matrix, written for a body-frame twist); orientation is held fixed in a step.
   It starts from the coarse poses (θ and θ + π are screened briefly, the better one continues) or a prior.
2. Finish: a signed point-to-line residual against the nearest same-orientation sub-pixel edge point,
   re-associated every iteration. The tensor lives on the pixel grid, and Canny marks one side of a
   step, so stage 1 alone is biased by up to half a pixel; this removes it.
Samples on the outline weigh 1, crease samples ``crease_weight``: on a white object against black the
outline always shows, a crease only where the lighting makes its faces differ. Visibility (facing plus a
splatted depth buffer) is refreshed every few iterations when the pose has moved. Optionally the table
normal from kinematics is a soft prior on the object's tilt (the paper's guess assumes the object lies
flat; an outline alone pins tilt weakly).

Covariance: σ̂²(JᵀWJ)⁻¹ from the finish residuals, inflated by the number of samples per correlation
length along an edge (systematic edge-location errors are correlated over tens of pixels; the length is
calibrated so that the bench's NEES is consistent), plus the prior's information, eigenvalues floored.
Depth along the optical axis comes out weakest because the fit makes it so; nothing here strengthens it.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from .edge_coarse import coarse_poses
from .edge_images import EdgeImage
from .edge_model import EdgeModel
from .edge_projection import linearize, project, projected_line_angle, se3_exp
from .edge_tensor import DistanceTensor
from .errors import InputError, MeasurementError
from .measurements import CamPose

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ImprovedSettings:
    n_bins: int = 6
    truncate_px: float = 15.0
    orientation_penalty_px: float = 4.0
    huber_px: float = 2.0
    inlier_px: float = 3.0
    max_iterations: int = 40
    refresh_every: int = 5            # iterations between visibility checks; refreshed only if the pose
    refresh_rad: float = 0.03         # moved by more than these since the last depth buffer
    refresh_m: float = 0.004
    screen_iterations: int = 4        # each start gets this many; only the best start goes on,
    close_ratio: float = 1.5          # with the runner-up when its cost is within this factor
    max_samples: int = 300            # per view, evenly thinned beyond this
    min_inlier_fraction: float = 0.5
    min_samples: int = 30
    step_tol_rad: float = 2e-5        # converged: a step below these, or a relative decrease < cost_tol
    step_tol_m: float = 2e-6
    cost_tol: float = 1e-3
    finish_iterations: int = 10
    crease_weight: float = 0.3        # creases may not show (lighting); the outline always does
    finish_huber_px: float = 1.0
    finish_gate_px: float = 3.0
    finish_prior_px: float = 2.0      # the same in the finish, whose residuals are smaller
    up_prior_px: float = 5.0          # a tilt of one up-prior sigma weighs like this residual (px)
    correlation_px: float = 5.0       # residual correlation length along an edge (bench-calibrated)
    floor_rot_rad: float = 2e-4       # covariance eigenvalue floors (std), applied in a unit-scaled space
    floor_trans_m: float = 5e-5


@dataclass
class EdgeSolve:
    """A solve's measurement plus what ``bench speed`` and diagnostics need."""

    pose: CamPose
    solve_ms: float                   # wall clock
    iterations: int
    renders: int
    candidate_costs: list[float] = field(default_factory=list)
    solve_cpu_ms: float = float("nan")   # this process's CPU time: robust to a machine shared with others


def _huber_weights(r: np.ndarray, k: float) -> np.ndarray:
    a = np.abs(r)
    return np.where(a <= k, 1.0, k / np.maximum(a, 1e-12))


def _huber_cost(r: np.ndarray, k: float, weights: np.ndarray | None = None) -> float:
    a = np.abs(r)
    rho = np.where(a <= k, 0.5 * a**2, k * (a - 0.5 * k))
    return float(np.sum(rho if weights is None else rho * weights))


def _invalid(stamp_ns: int, camera_id: str, reason: str) -> CamPose:
    log.info("edge pose (improved) failed: %s", reason)
    return CamPose(stamp_ns, camera_id, np.full((4, 4), np.nan), np.full((6, 6), np.nan), float("nan"),
                   0.0, False, "improved", reason)


class _Fit:
    """One LM run from one start; holds the result and its diagnostics."""

    def __init__(self, tensor, model, K, width, height, settings, up_prior=None):
        self.tensor, self.model, self.K, self.w, self.h, self.s = tensor, model, K, width, height, settings
        self.renders = 0
        self.up_prior = up_prior   # None or (up_cam unit 3-vector, sigma rad)
        self._up_basis = None

    def prior_terms(self, T: np.ndarray, scale: float | None = None):
        """The table-normal prior as a 2-D residual and its 2×6 Jacobian, in units of ``scale``/σ.

        The residual is the object's z axis in the camera frame minus the known table normal, on the
        plane perpendicular to that normal; ∂(R Exp(ω) e_z)/∂ω = −R [e_z]×.
        """
        if self.up_prior is None:
            return np.zeros(0), np.zeros((0, 6))
        up, sigma = self.up_prior
        k = (self.s.up_prior_px if scale is None else scale) / sigma
        if self._up_basis is None:
            self._up_basis = _perpendicular_basis(up)
        B = self._up_basis
        R = T[:3, :3]
        r = B @ (R[:, 2] - up) * k
        J = np.zeros((2, 6))
        J[:, :3] = B @ (R @ _MINUS_SKEW_EZ) * k
        return r, J

    def _visible(self, T, occlusion: bool = True):
        if occlusion:
            self.renders += 1
        idx = self.model.visible(T, self.K, self.w, self.h, occlusion=occlusion)
        if len(idx) > self.s.max_samples:
            idx = idx[np.linspace(0, len(idx) - 1, self.s.max_samples).round().astype(int)]
        self.idx = idx
        return self.model.samples.points[idx], self.model.samples.directions[idx]

    @property
    def idx(self) -> np.ndarray:
        """Indices of the model samples in use (the current visible set)."""
        return self._idx

    @idx.setter
    def idx(self, idx: np.ndarray) -> None:
        self._idx = idx
        self._outline = self.model.silhouette_test(idx)    # gathered once per visible set

    def sample_weights(self, T) -> np.ndarray:
        """Per-sample weights: 1 on the outline, ``crease_weight`` on creases (they may not show)."""
        return np.where(self._outline(T), 1.0, self.s.crease_weight)

    def run(self, T0: np.ndarray, max_iterations: int, occlusion: bool = True, lam: float = 1e-3):
        """LM on the distance tensor from T0: (pose, samples, directions, converged, iterations, reason).

        Without ``occlusion`` visibility is by facing only (no depth buffer): cheap enough to screen starts.
        ``lam`` is the starting damping; the last one is left in ``self.lam``, so that a run continued
        from a screened start picks up where it stopped instead of rediscovering the damping.
        """
        s = self.s
        T = T0.copy()
        self.lam = lam
        converged = False
        it = 0
        P, D = self._visible(T, occlusion)
        T_seen = T
        if len(P) < s.min_samples:
            return T, P, D, False, it, f"only {len(P)} model edge samples visible at the start pose"
        for it in range(1, max_iterations + 1):
            if it > 1 and (it - 1) % s.refresh_every == 0 and _moved(T_seen, T, s.refresh_rad, s.refresh_m):
                P, D = self._visible(T, occlusion)
                T_seen = T
                if len(P) < s.min_samples:
                    return T, P, D, False, it, f"only {len(P)} model edge samples visible"
            # The samples' image orientations are held fixed within a step.
            uv, J_uv, angles = linearize(P, D, T, self.K)
            r, grad = self.tensor.lookup(uv, angles)
            J = np.matmul(grad[:, None, :], J_uv)[:, 0]      # ∇D · ∂u/∂ξ
            rp, Jp = self.prior_terms(T)
            sw = self.sample_weights(T)
            cost = _huber_cost(r, s.huber_px, sw) + 0.5 * float(rp @ rp)
            w = _huber_weights(r, s.huber_px) * sw
            H = J.T @ (w[:, None] * J) + Jp.T @ Jp
            g = J.T @ (w * r) + Jp.T @ rp
            accepted = False
            while lam < 1e8:
                A = H + lam * np.diag(np.diag(H) + 1e-9)
                try:
                    delta = -np.linalg.solve(A, g)
                except np.linalg.LinAlgError:
                    lam *= 10
                    continue
                # Converged when even the quadratic model promises less than the tolerance: raising
                # λ only shrinks the step, so trying on would cost renders-free but many lookups
                # for a gain that the accepted-step test below would call converged anyway.
                if _small_step(delta, s) or _predicted_decrease(H, g, delta) < s.cost_tol * cost:
                    break
                T_new = T @ se3_exp(delta)
                r_new = self.tensor.lookup_distance(project(P, T_new, self.K), angles)
                rp_new, _ = self.prior_terms(T_new)
                cost_new = _huber_cost(r_new, s.huber_px, sw) + 0.5 * float(rp_new @ rp_new)
                if cost_new < cost:
                    T, lam, accepted = T_new, max(lam / 10, 1e-7), True
                    break
                lam *= 10
            if not accepted:
                converged = True      # no step lowers the cost: a minimum, at this tolerance
                break
            if _small_step(delta, s) or cost - cost_new < s.cost_tol * cost:
                converged = True
                break
        self.lam = lam
        if not converged:
            return T, P, D, False, it, f"no convergence within {max_iterations} iterations"
        return T, P, D, True, it, ""

    def finish(self, T: np.ndarray, P: np.ndarray, D: np.ndarray):
        """Signed point-to-line refinement against the nearest same-orientation sub-pixel edge point.

        The distance tensor sits on the pixel grid, so its minimum is off by up to half a pixel where
        Canny marked one side of a step; this finish removes that bias. Associations are redone every
        iteration (ICP-style) and a step is kept only if it lowers the robust cost.
        Returns (pose, signed residuals, Jacobian, inlier mask over the samples, iterations).
        """
        s = self.s
        lam = 1e-4
        it = 0
        r, J, found = self._point_to_line(T, P, D)
        for _ in range(s.finish_iterations):
            it += 1
            if found.sum() < s.min_samples:
                break
            sw = self.sample_weights(T) * found
            w = _huber_weights(r, s.finish_huber_px) * sw
            rp, Jp = self.prior_terms(T, s.finish_prior_px)
            H = J.T @ (w[:, None] * J) + Jp.T @ Jp
            g = J.T @ (w * r) + Jp.T @ rp
            delta = -np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-12), g)
            # Settled (the same rules as the basin stage): a negligible step or promised gain.
            cost = _huber_cost(r, s.finish_huber_px, sw) + 0.5 * float(rp @ rp)
            if _small_step(delta, s) or _predicted_decrease(H, g, delta) < s.cost_tol * cost:
                break
            T_new = T @ se3_exp(delta)
            r_new, _, found_new = self._point_to_line(T_new, P, D, jacobian=False)
            rp_new, _ = self.prior_terms(T_new, s.finish_prior_px)
            # Compare on the samples matched both times, so a changed association cannot fake a gain.
            both = found & found_new
            cost_new = _huber_cost(r_new[both], s.finish_huber_px, sw[both]) + 0.5 * float(rp_new @ rp_new)
            cost = _huber_cost(r[both], s.finish_huber_px, sw[both]) + 0.5 * float(rp @ rp)
            if cost_new >= cost:
                lam *= 10
                if lam > 1e4:
                    break
                continue          # same pose: its residuals and Jacobian stand
            T, lam = T_new, max(lam / 10, 1e-8)
            r, J, found = self._point_to_line(T, P, D)
            if cost - cost_new < s.cost_tol * cost:
                break
        return T, r, J, found, it

    def _point_to_line(self, T, P, D, jacobian: bool = True):
        if jacobian:
            uv, J_uv, angles = linearize(P, D, T, self.K)
        else:
            uv, J_uv, angles = project(P, T, self.K), None, projected_line_angle(P, D, T, self.K)
        q, n, found = self.tensor.nearest_edges(uv, angles, self.s.finish_gate_px)
        r = np.einsum("nk,nk->n", n, uv - q)
        r[~found] = 0.0
        if J_uv is None:
            return r, None, found
        J = np.matmul(n[:, None, :], J_uv)[:, 0]
        J[~found] = 0.0
        return r, J, found


def _small_step(delta: np.ndarray, s: ImprovedSettings) -> bool:
    return bool(np.linalg.norm(delta[:3]) < s.step_tol_rad and np.linalg.norm(delta[3:]) < s.step_tol_m)


def _predicted_decrease(H: np.ndarray, g: np.ndarray, delta: np.ndarray) -> float:
    """Cost decrease the Gauss-Newton model predicts for a step (positive for a damped LM step)."""
    return float(-(g @ delta) - 0.5 * delta @ H @ delta)


_MINUS_SKEW_EZ = -np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])   # −[e_z]×


def _perpendicular_basis(n: np.ndarray) -> np.ndarray:
    """2×3 orthonormal rows spanning the plane perpendicular to unit vector n."""
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    b1 = np.cross(n, a)
    b1 /= np.linalg.norm(b1)
    return np.vstack([b1, np.cross(n, b1)])


def _moved(A: np.ndarray, B: np.ndarray, rad: float, m: float) -> bool:
    dR = A[:3, :3].T @ B[:3, :3]
    angle = np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))
    return bool(angle > rad or np.linalg.norm(A[:3, 3] - B[:3, 3]) > m)


def _covariance(J: np.ndarray, r: np.ndarray, weights: np.ndarray, spacing_px: float,
                settings: ImprovedSettings, prior_info: np.ndarray | None = None) -> np.ndarray:
    """σ̂²(JᵀWJ)⁻¹ over the weighted inliers (weight 0 = outlier), inflated for correlated samples, plus
    any prior's information, with eigenvalues floored at the floor stds (in a space scaled so that both
    floors are 1)."""
    dof = max(1.0, float(weights.sum()) - 6)
    sigma2 = max(float(weights @ r**2) / dof, 1e-6)
    # Neighbouring samples closer than the correlation length see the same pixels: count them once.
    inflation = max(1.0, settings.correlation_px / max(spacing_px, 1e-6))
    info = (J.T @ (weights[:, None] * J)) / (sigma2 * inflation)
    if prior_info is not None:
        info = info + prior_info
    scale = np.array([settings.floor_rot_rad] * 3 + [settings.floor_trans_m] * 3)
    Hs = info * np.outer(scale, scale)
    evals, evecs = np.linalg.eigh(0.5 * (Hs + Hs.T))
    evals = np.maximum(evals, 1e-12)
    cov_s = (evecs / evals) @ evecs.T
    # Floor the eigenvalues at the floor stds (1 in the scaled space).
    ce, cv = np.linalg.eigh(0.5 * (cov_s + cov_s.T))
    cov_s = (cv * np.maximum(ce, 1.0)) @ cv.T
    cov = cov_s * np.outer(scale, scale)
    return 0.5 * (cov + cov.T)


def solve(edges: EdgeImage, K: np.ndarray, model: EdgeModel, *, prior: np.ndarray | None = None,
          depth_m: np.ndarray | None = None, up_cam=(0.0, 0.0, -1.0), default_depth_m: float | None = None,
          up_sigma_rad: float | None = None, settings: ImprovedSettings = ImprovedSettings(),
          stamp_ns: int = 0, camera_id: str = "rgbd") -> EdgeSolve:
    """Estimate ``cam_T_obj`` from an edge image; from ``prior`` when given, else from the coarse poses.

    ``up_cam`` is the table normal in the camera frame (from kinematics). With ``up_sigma_rad`` it also
    becomes a soft prior that the object rests flat (its z axis along the normal, within that sigma):
    the paper's guess assumes exactly that, and it pins the tilts an outline alone leaves weak. The
    covariance then includes that prior's information.
    """
    t0, c0 = time.perf_counter(), time.process_time()

    def done(pose, iterations=0, renders=0, costs=()):
        return EdgeSolve(pose, (time.perf_counter() - t0) * 1e3, iterations, renders, list(costs),
                         (time.process_time() - c0) * 1e3)

    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        return done(_invalid(stamp_ns, camera_id, f"intrinsics must be a finite 3x3 matrix, got {K.shape}"))
    if not edges.valid:
        return done(_invalid(stamp_ns, camera_id, f"edge image invalid: {edges.reason}"))
    h, w = edges.shape
    try:
        tensor = DistanceTensor.build(edges, settings.n_bins, settings.truncate_px,
                                      settings.orientation_penalty_px)
        starts = [np.asarray(prior, float)] if prior is not None else coarse_poses(
            edges, K, model, depth_m=depth_m, default_depth_m=default_depth_m, up_cam=up_cam)
    except InputError as exc:
        return done(_invalid(stamp_ns, camera_id, str(exc)))

    up_prior = None
    if up_sigma_rad is not None:
        up = np.asarray(up_cam, dtype=np.float64)
        if not (up_sigma_rad > 0 and up.shape == (3,) and np.all(np.isfinite(up)) and np.linalg.norm(up) > 0):
            return done(_invalid(stamp_ns, camera_id, f"up prior needs a finite up_cam and sigma > 0, got "
                                 f"{up_cam!r}, {up_sigma_rad!r}"))
        up_prior = (up / np.linalg.norm(up), float(up_sigma_rad))
    fit = _Fit(tensor, model, K, w, h, settings, up_prior)

    def mean_cost(T, P, D):
        r = tensor.lookup_distance(project(P, T, K), projected_line_angle(P, D, T, K))
        sw = fit.sample_weights(T)
        return _huber_cost(r, settings.huber_px, sw) / max(float(sw.sum()), 1e-9)

    iterations = 0
    costs = []
    screened = []
    multi = len(starts) > 1
    for T0 in starts:
        T, P, D, ok, it, reason = fit.run(T0, settings.screen_iterations if multi else settings.max_iterations,
                                          occlusion=not multi)
        iterations += it
        if len(P) < settings.min_samples:
            costs.append(float("inf"))
            continue
        c = mean_cost(T, P, D)
        costs.append(c)
        screened.append((c, T, P, D, fit.idx, ok, reason, fit.lam))
    screened.sort(key=lambda c: c[0])
    # Continue the best start; when the runner-up is close (a near-symmetric outline), continue it too
    # and keep whichever ends lower: a short screen cannot tell θ from θ + π there.
    finalists = screened[:1] + [c for c in screened[1:2] if c[0] < settings.close_ratio * screened[0][0]]
    best = None
    for c, T, P, D, idx, ok, reason, lam in finalists:
        if multi:
            T, P, D, ok, it, reason = fit.run(T, settings.max_iterations, lam=lam)
            iterations += it
            idx = fit.idx
            if len(P) < settings.min_samples:
                continue
            c = mean_cost(T, P, D)
        if best is None or c < best[0]:
            best = (c, T, P, D, idx, ok, reason)
    if best is None:
        return done(_invalid(stamp_ns, camera_id, "no start pose left enough visible model edges"),
                    iterations, fit.renders, costs)
    final_cost, T, P, D, fit.idx, ok, reason = best
    weights = np.zeros(len(P))
    if ok:
        T, r, J, found, it = fit.finish(T, P, D)
        iterations += it
        inliers = found & (np.abs(r) <= settings.inlier_px)
        weights = fit.sample_weights(T) * inliers
    else:
        inliers = np.zeros(len(P), bool)
    inlier_fraction = float(inliers.mean()) if len(P) else 0.0
    if ok and inlier_fraction < settings.min_inlier_fraction:
        ok, reason = False, f"inlier fraction {inlier_fraction:.2f} below {settings.min_inlier_fraction}"
    if ok and inliers.sum() < settings.min_samples:
        ok, reason = False, f"only {int(inliers.sum())} inlier samples"
    if not ok:
        pose = _invalid(stamp_ns, camera_id, reason)
        pose.inlier_fraction = inlier_fraction
        return done(pose, iterations, fit.renders, costs)
    uv = project(P, T, K)
    spacing_px = float(np.median(np.linalg.norm(np.diff(uv, axis=0), axis=1))) if len(uv) > 1 else 1.0
    try:
        prior_info = None
        if up_prior is not None:
            _, Jp = fit.prior_terms(T, 1.0)        # in rad/σ units: JᵀJ is the prior's information
            prior_info = Jp.T @ Jp
        cov = _covariance(J, r, weights, spacing_px, settings, prior_info)
        pose = CamPose(stamp_ns, camera_id, T, cov, final_cost, inlier_fraction, True, "improved")
    except MeasurementError as exc:
        pose = _invalid(stamp_ns, camera_id, f"non-finite result: {exc}")
    return done(pose, iterations, fit.renders, costs)


def estimate_pose(edges: EdgeImage, K: np.ndarray, model: EdgeModel, **kwargs) -> CamPose:
    """``solve(...)`` returning only the measurement."""
    return solve(edges, K, model, **kwargs).pose
