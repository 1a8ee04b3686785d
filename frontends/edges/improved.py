"""Edge-based object pose, vtloc's improved form: model edges against a distance tensor.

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

The two LM stages live in ``fit``, the projection and its Jacobian in ``projection``; this
module chooses the starts, runs the stages, gates the result and forms the measurement.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from vtloc.frontends.core.errors import InputError, MeasurementError
from vtloc.frontends.core.measurements import CamPose
from vtloc.frontends.edges.coarse import coarse_poses
from vtloc.frontends.edges.depth_check import DepthCheck
from vtloc.frontends.edges.fit import EdgeFit, FitRun, huber_cost
from vtloc.frontends.edges.images import EdgeImage
from vtloc.frontends.edges.model import EdgeModel
from vtloc.frontends.edges.projection import project, projected_line_angle
from vtloc.frontends.edges.settings import ImprovedSettings
from vtloc.frontends.edges.table import TablePlane, off_table
from vtloc.frontends.edges.tensor import DistanceTensor

log = logging.getLogger(__name__)

# an edge solve's reasons when the depth or the table dropped every fit (a look-alike beside the object)
DEPTH_DISAGREES = "every fit puts the object where the depth sees another surface"
OFF_TABLE = "every fit leaves the object off the table"
MAX_FULL_FITS = 4         # full fits tried in screen order when the best ones are implausible

DEFAULT_SETTINGS = ImprovedSettings()


@dataclass
class _Finished:
    """A full fit after the finish stage: the refined pose and, when it passed the inlier gates, its
    covariance (else None, with why), the inlier fraction and the finish's iterations."""

    cam_T_obj: np.ndarray
    cov: np.ndarray | None
    inlier_fraction: float
    iterations: int
    reason: str = ""


@dataclass
class _Screened:
    """A start after its screening run: the mean cost there, the run, and the fit's state to continue it
    (the visibility index and the damping); ``finished`` once the table check has finished it early."""

    cost: float
    run: FitRun
    idx: object
    lam: float
    finished: _Finished | None = None


@dataclass
class EdgeSolve:
    """A solve's measurement plus what ``bench speed`` and diagnostics need."""

    pose: CamPose
    solve_ms: float                   # wall clock
    iterations: int
    renders: int
    candidate_costs: list[float] = field(default_factory=list)
    solve_cpu_ms: float = float("nan")   # this process's CPU time: robust to a machine shared with others


def _invalid(stamp_ns: int, camera_id: str, reason: str) -> CamPose:
    log.info("edge pose (improved) failed: %s", reason)
    return CamPose(stamp_ns, camera_id, np.full((4, 4), np.nan), np.full((6, 6), np.nan), float("nan"),
                   0.0, False, "improved", reason)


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


def _finish(fit: EdgeFit, run: FitRun, settings: ImprovedSettings, up_prior) -> _Finished:
    """The finish stage from a converged full fit, the inlier gates, and the covariance."""
    finish = fit.finish(run.cam_T_obj, run.points, run.directions)
    T, r, J, found, P = finish.cam_T_obj, finish.residuals, finish.jacobian, finish.found, run.points
    inliers = found & (np.abs(r) <= settings.inlier_px)
    weights = fit.sample_weights(T) * inliers
    inlier_fraction = float(inliers.mean()) if len(P) else 0.0
    if inlier_fraction < settings.min_inlier_fraction:
        return _Finished(T, None, inlier_fraction, finish.iterations,
                         f"inlier fraction {inlier_fraction:.2f} below {settings.min_inlier_fraction}")
    if inliers.sum() < settings.min_samples:
        return _Finished(T, None, inlier_fraction, finish.iterations, f"only {int(inliers.sum())} inlier samples")
    uv = project(P, T, fit.K)
    spacing_px = float(np.median(np.linalg.norm(np.diff(uv, axis=0), axis=1))) if len(uv) > 1 else 1.0
    prior_info = None
    if up_prior is not None:
        _, Jp = fit.prior_terms(T, 1.0)        # in rad/σ units: JᵀJ is the prior's information
        prior_info = Jp.T @ Jp
    cov = _covariance(J, r, weights, spacing_px, settings, prior_info)
    return _Finished(T, cov, inlier_fraction, finish.iterations)


def solve(edges: EdgeImage, K: np.ndarray, model: EdgeModel, *, prior: np.ndarray | None = None,
          depth_m: np.ndarray | None = None, up_cam=(0.0, 0.0, -1.0), default_depth_m: float | None = None,
          up_sigma_rad: float | None = None, settings: ImprovedSettings = DEFAULT_SETTINGS,
          stamp_ns: int = 0, camera_id: str = "rgbd", table: TablePlane | None = None,
          depth_check: DepthCheck | None = None) -> EdgeSolve:
    """Estimate ``cam_T_obj`` from an edge image; from ``prior`` when given, else from the coarse poses.

    ``up_cam`` is the table normal in the camera frame (from kinematics). With ``up_sigma_rad`` it also
    becomes a soft prior that the object rests flat (its z axis along the normal, within that sigma):
    the paper's guess assumes exactly that, and it pins the tilts an outline alone leaves weak. The
    covariance then includes that prior's information. With ``table``, a start whose fit leaves the
    object off the table (``table.off_table``: fitted to the top of a look-alike beside it) is dropped, and
    so is a final pose that does; with ``depth_check``, so is a fit where the measured depth sees another
    surface (the object laid over a look-alike's footprint).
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
    fit = EdgeFit(tensor, model, K, w, h, settings, up_prior)

    def implausible(sc: _Screened) -> str:
        """'' if the fit may be the object; else which check it fails (the depth's verdict first). Off the
        table by more than the tolerance, a converged fit is finished early for its covariance: its own
        range uncertainty may cover the gap (``TablePlane.sigmas``)."""
        run, T = sc.run, sc.run.cam_T_obj
        if depth_check is not None and depth_check.disagrees(model.mesh, T):
            return DEPTH_DISAGREES
        if not off_table(model.mesh, T, table):
            return ""
        if table.sigmas > 0 and run.converged:
            done_fit = sc.finished = _finish(fit, run, settings, up_prior)
            if done_fit.cov is not None and not off_table(model.mesh, done_fit.cam_T_obj, table, done_fit.cov):
                return ""
        return OFF_TABLE

    def mean_cost(T, P, D):
        r = tensor.lookup_distance(project(P, T, K), projected_line_angle(P, D, T, K))
        sw = fit.sample_weights(T)
        return huber_cost(r, settings.huber_px, sw) / max(float(sw.sum()), 1e-9)

    iterations = 0
    costs = []
    screened: list[_Screened] = []
    dropped: list[str] = []   # why full fits were dropped as implausible (a look-alike beside the object)
    multi = len(starts) > 1
    for T0 in starts:
        run = fit.run(T0, settings.screen_iterations if multi else settings.max_iterations,
                      occlusion=not multi, lam=settings.initial_lambda)
        iterations += run.iterations
        if len(run.points) < settings.min_samples:
            costs.append(float("inf"))
            continue
        c = mean_cost(run.cam_T_obj, run.points, run.directions)
        costs.append(c)
        screened.append(_Screened(c, run, fit.idx, fit.lam))
    screened.sort(key=lambda sc: sc.cost)
    # Continue the best start; when the runner-up is close (a near-symmetric outline), continue it too
    # and keep whichever ends lower: a short screen cannot tell θ from θ + π there. The table and depth
    # judge only full fits (a short screen has not settled in range yet): an implausible one gives way to
    # the next start, up to ``MAX_FULL_FITS`` full fits.
    best: _Screened | None = None
    best_screen_cost, full_fits, runners_up = float("inf"), 0, 0
    for sc in screened:
        if full_fits >= MAX_FULL_FITS or runners_up >= 1:
            break
        if best is not None:
            if sc.cost >= settings.close_ratio * best_screen_cost:
                break
            runners_up += 1
        screen_cost = sc.cost
        if multi:
            full_fits += 1
            run = fit.run(sc.run.cam_T_obj, settings.max_iterations, lam=sc.lam)
            iterations += run.iterations
            if len(run.points) < settings.min_samples:
                continue
            sc = _Screened(mean_cost(run.cam_T_obj, run.points, run.directions), run, fit.idx, fit.lam)
        why = implausible(sc)
        if why:
            dropped.append(why)
            continue
        if best is None:
            best, best_screen_cost = sc, screen_cost
        elif sc.cost < best.cost:
            best = sc
        if not multi:
            break
    if best is None:
        why = (DEPTH_DISAGREES if DEPTH_DISAGREES in dropped else OFF_TABLE) if dropped \
            else "no start pose left enough visible model edges"
        return done(_invalid(stamp_ns, camera_id, why), iterations, fit.renders, costs)
    final_cost, fit.idx = best.cost, best.idx
    run = best.run
    if not run.converged:
        return done(_invalid(stamp_ns, camera_id, run.reason), iterations, fit.renders, costs)
    result = best.finished or _finish(fit, run, settings, up_prior)
    iterations += result.iterations
    if result.cov is None:
        pose = _invalid(stamp_ns, camera_id, result.reason)
        pose.inlier_fraction = result.inlier_fraction
        return done(pose, iterations, fit.renders, costs)
    try:
        pose = CamPose(stamp_ns, camera_id, result.cam_T_obj, result.cov, final_cost, result.inlier_fraction, True,
                       "improved")
    except MeasurementError as exc:
        pose = _invalid(stamp_ns, camera_id, f"non-finite result: {exc}")
    return done(pose, iterations, fit.renders, costs)


def estimate_pose(edges: EdgeImage, K: np.ndarray, model: EdgeModel, **kwargs) -> CamPose:
    """``solve(...)`` returning only the measurement."""
    return solve(edges, K, model, **kwargs).pose
