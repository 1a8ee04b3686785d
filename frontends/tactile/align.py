"""Improved tactile alignment: contact-masked point-to-plane Gauss-Newton, coarse to fine.

The paper's residuals (depth and normal differences), but only over the contact mask, where the gel
really touches; minimized by trust-region Gauss-Newton with analytic Jacobians (``heightmap``)
on pyramid levels 3 → 2 (optionally a final level-1 pass), against one reference render shared by all
starts. Steps are taken only in the numerically present subspace (``info``), so a flat patch
never moves the pose along directions it cannot see, and at the end every direction that is not
claimed (too weak) is put back to the prior, at the estimate. A coarse correlation search
(``candidates``) widens the basin to the vision prior's few mm and gives several candidates on
repetitive texture. The result is a ``Tactile`` with the rank-aware information matrix.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from vtloc.frontends.core.errors import MeshError
from vtloc.frontends.core.measurements import Tactile, TactileCandidate
from vtloc.frontends.core.poses import check_matrix4, inverse
from vtloc.frontends.core.rig import GelSightConfig
from vtloc.frontends.gelsight.view import GelRenderer, GelView, renderer_near
from vtloc.frontends.tactile.candidates import rank_candidates, shift_peaks, translate_in_gel
from vtloc.frontends.tactile.heightmap import HeightModel, Linearization, linearize, measured_points
from vtloc.frontends.tactile.info import (
    Observability,
    local,
    observability,
    quality_for_rank,
    retract,
    tangent_scale,
)
from vtloc.frontends.tactile.inputs import TouchMaps, at_level, check_touch

log = logging.getLogger(__name__)

METHOD = "improved"


@dataclass(frozen=True)
class AlignSettings:
    levels: tuple[int, ...] = (3, 2)          # coarse to fine, every start
    iterations: tuple[int, ...] = (8, 5)
    final_level: int | None = None               # the leading candidate, once more at this level
    final_iterations: int = 3
    search: bool = True                       # correlation search for in-plane shifts at levels[0]
    search_margin_mm: float = 6.0
    max_peaks: int = 7
    model_margin_mm: float = 1.5              # reference map beyond the contact (plus the search margin)
    crop_margin_mm: float = 0.5               # mesh kept beyond the reference maps' window
    huber_sigmas: float = 3.0
    depth_sigma_floor_mm: float = 0.003
    normal_sigma_floor: float = 0.01
    correlation_px: float = 20.0              # level-0 px per independent sample (gel low-pass, misfit); see bench chi2
    max_step_mm: float = 1.0                  # trust region of one step, scaled tangent
    max_step_deg: float = 1.0                 # and of its rotation
    reset_sigmas: float = 1.0                 # how far a weak, unclaimed direction goes back to the prior
    max_turn_deg: float = 8.0                 # farther from the prior than this is a divergence, not a fit
    cost_clip_mm: float = 0.05                # truncated-quadratic cost used to rank candidates
    min_hit_fraction: float = 0.6             # of the mask that the mesh must cover at the estimate
    prune_ratio: float = 3.0                  # starts this much worse than the best after levels[0] stop
    tie_ratio: float = 1.5
    tie_abs_mm2: float = 1e-4                 # costs this close are equal fits at the noise floor ((0.01 mm)²)
    max_candidates: int = 5
    max_points: int = 2000                    # contact points per level (even stride) in the solve


def robust_sigma(r: np.ndarray, floor: float) -> float:
    if r.size == 0:
        return floor
    return max(floor, 1.4826 * float(np.median(np.abs(r - np.median(r)))))


class Problem:
    """Whitened, Huber-weighted normal equations of one linearization, in the scaled tangent."""

    def __init__(self, lin: Linearization, level: int, lever_mm: float, st: AlignSettings,
                 pixels_per_point: float = 1.0):
        self.sigma_d = robust_sigma(lin.r_d, st.depth_sigma_floor_mm)
        self.sigma_n = robust_sigma(lin.r_n.ravel(), st.normal_sigma_floor)
        k = st.huber_sigmas * self.sigma_d
        a = np.abs(lin.r_d)
        wd = np.where(a <= k, 1.0, k / np.maximum(a, 1e-12)) / self.sigma_d**2
        wn = 1.0 / self.sigma_n**2
        S = tangent_scale(lever_mm)
        Jd = lin.J_d / S
        Jn = (lin.J_n / S).reshape(-1, 6)
        # Neighbouring pixels are not independent (the gel low-passes): one sample per correlation area.
        # A subsampled point stands for pixels_per_point pixels, but never for more than one sample.
        corr = max(1.0, (st.correlation_px / 2**level) ** 2 / pixels_per_point)
        self.H_s = (Jd.T @ (wd[:, None] * Jd) + wn * (Jn.T @ Jn)) / corr
        self.g_s = (Jd.T @ (wd * lin.r_d) + wn * (Jn.T @ lin.r_n.ravel())) / corr
        self.obs: Observability = observability(self.H_s, S)


def truncated_cost(lin: Linearization, clip_mm: float) -> float:
    """Mean over the contact of min(r_d², clip²), uncovered contact pixels counted at the clip (mm²)."""
    c2 = clip_mm**2
    return (float(np.minimum(lin.r_d**2, c2).sum()) + (lin.n_mask - lin.n_hit) * c2) / max(1, lin.n_mask)


def huber_cost(lin: Linearization, k: float) -> float:
    """Mean Huber loss of the depth residuals over the contact, uncovered pixels at the loss of 2k (mm²)."""
    a = np.abs(lin.r_d)
    rho = np.where(a <= k, 0.5 * a**2, k * (a - 0.5 * k))
    return (float(rho.sum()) + (lin.n_mask - lin.n_hit) * 1.5 * k**2) / max(1, lin.n_mask)


@dataclass
class LevelResult:
    T: np.ndarray
    lin: Linearization
    problem: Problem | None
    cost: float


class Aligner:
    """One touch against one mesh: the pyramid, the rendered reference maps and the per-level solver.

    Every start is an in-plane shift of the prior, so one reference map per level, rendered at the prior
    over the contact grown by the search margin, serves all of them (``heightmap``).
    """

    def __init__(self, mesh, base: TouchMaps, gel_cfg: GelSightConfig, st: AlignSettings):
        self.mesh, self.base, self.st = mesh, base, st
        wanted = {*st.levels} | ({st.final_level} if st.final_level is not None else set())
        self.levels = {lv: at_level(base, gel_cfg, lv) for lv in sorted(wanted)}
        self.points = {lv: measured_points(m, st.max_points) for lv, m in self.levels.items()}
        # Each kept point stands for this many contact pixels at its level (see Problem).
        self.pixels_per_point = {lv: max(1.0, m.mask.sum() / max(1, len(self.points[lv][0])))
                                 for lv, m in self.levels.items()}
        self.lever_mm = max(1.0, float(np.sqrt(base.area_mm2 / np.pi)))
        self.contact_view = base.view.crop(*base.bbox())
        self.renders = 0

    def renderer_near(self, T: np.ndarray, margin_mm: float) -> GelRenderer:
        return renderer_near(self.mesh, T, self.contact_view, margin_mm)

    def models(self, renderer: GelRenderer, T: np.ndarray, margin_mm: float) -> list[HeightModel]:
        """Reference maps for ``st.levels`` (coarse first): one render at the finest of them, over the
        coarsest level's contact box grown by ``margin_mm``, and block means for the coarser ones."""
        coarse, fine = self.st.levels[0], self.st.levels[-1]
        maps = self.levels[coarse]
        pad = int(np.ceil(margin_mm / maps.view.pixmm))
        u0, v0, w, h = maps.bbox()
        crop = maps.view.crop(u0, v0, w, h)
        f = 2 ** (coarse - fine)
        view = GelView((w + 2 * pad) * f, (h + 2 * pad) * f, crop.pixmm / f, crop.cx_mm, crop.cy_mm)
        self.renders += 1
        chain = [HeightModel.render(renderer, T, view)]
        for _ in range(coarse - fine):
            chain.append(chain[-1].coarser())
        by_level = {fine + i: m for i, m in enumerate(chain)}
        return [by_level[lv] for lv in self.st.levels]

    def model_at(self, renderer: GelRenderer, T: np.ndarray, level: int, margin_mm: float) -> HeightModel:
        """The mesh at T rendered over one level's contact box grown by ``margin_mm``."""
        maps = self.levels[level]
        pad = int(np.ceil(margin_mm / maps.view.pixmm))
        u0, v0, w, h = maps.bbox()
        crop = maps.view.crop(u0, v0, w, h)
        self.renders += 1
        return HeightModel.render(renderer, T, GelView(w + 2 * pad, h + 2 * pad, crop.pixmm, crop.cx_mm, crop.cy_mm))

    def solve(self, model: HeightModel, T: np.ndarray, level: int, iterations: int) -> LevelResult:
        """Trust-region Gauss-Newton in the observed subspace against one reference map."""
        st = self.st
        pts, nrm = self.points[level]
        lin = linearize(model, T, pts, nrm)
        best = LevelResult(T, lin, self._problem(lin, level), truncated_cost(lin, st.cost_clip_mm))
        # Steps are judged by a Huber cost scaled to the start's misfit: a truncated cost is flat (and
        # would refuse every step) when the prior is farther off than its clip, e.g. mm along the normal.
        k = max(st.cost_clip_mm, st.huber_sigmas * best.problem.sigma_d) if best.problem else st.cost_clip_mm
        best_h = huber_cost(lin, k)
        radius = st.max_step_mm
        for _ in range(iterations):
            if best.problem is None:
                break
            step = best.problem.obs.solve(best.problem.H_s, best.problem.g_s)
            norm = float(np.linalg.norm(step * best.problem.obs.scale))
            if norm > radius:
                step *= radius / norm
            turn = float(np.linalg.norm(step[:3]))
            if turn > np.radians(st.max_step_deg):   # a small contact's lever makes mm cheap in rotation
                step *= np.radians(st.max_step_deg) / turn
            T_try = retract(best.T, step)
            lin = linearize(model, T_try, pts, nrm)
            cost_h = huber_cost(lin, k)
            if cost_h <= best_h:
                best_h = cost_h
                best = LevelResult(T_try, lin, self._problem(lin, level), truncated_cost(lin, st.cost_clip_mm))
                if norm < 1e-4:
                    break
            else:
                radius = 0.5 * min(radius, norm)
                if radius < 1e-4:
                    break
        return best

    def _problem(self, lin: Linearization, level: int) -> Problem | None:
        if lin.n_hit < 6:
            return None
        return Problem(lin, level, self.lever_mm, self.st, self.pixels_per_point[level])

    def refine(self, models: list[HeightModel], T: np.ndarray, prior: np.ndarray,
               coarse_costs: list[float]) -> LevelResult | None:
        """Coarse to fine from T; None when the coarse level is clearly worse than another start's was.

        ``coarse_costs`` holds every start's cost at the coarsest level (this one's is appended).
        """
        st = self.st
        res = None
        for i, (model, lv, n_it) in enumerate(zip(models, st.levels, st.iterations)):
            res = self.solve(model, T, lv, n_it)
            T = res.T
            if i == 0:
                best = min(coarse_costs, default=None)
                coarse_costs.append(res.cost)
                if best is not None and res.cost > max(st.prune_ratio * best, best + st.tie_abs_mm2):
                    return None
        if res is None or res.problem is None:
            return res
        return self.keep_observed(models[-1], res, prior, st.levels[-1])

    def keep_observed(self, model: HeightModel, res: LevelResult, prior: np.ndarray, level: int) -> LevelResult:
        """Put every unclaimed direction back toward the prior, then polish.

        The split is taken at the estimate, whose unobserved directions are those of the measured
        surface (for a plane: the shift along it and the turn about its normal), not the prior's. Weak
        but present directions go back at most ``reset_sigmas`` of their std (``unclaimed_reset``).
        """
        xi = res.problem.obs.unclaimed_reset(local(res.T, prior), self.st.reset_sigmas)
        if np.linalg.norm(xi * res.problem.obs.scale) < 1e-4:
            return res
        return self.solve(model, retract(res.T, xi), level, 2)


def align(depth_mm, normals, mask, mesh, prior_gel_T_obj, gel_cfg: GelSightConfig, stamp_ns: int = 0,
          settings: AlignSettings | None = None) -> Tactile:
    """The improved alignment of a touch to the mesh, starting from the vision prior ``prior_gel_T_obj``.

    ``depth_mm``, ``normals`` and ``mask`` are the reconstruction's maps (indentation, sensor-facing unit
    normals in the gel frame, contact); poses are in metres. Bad input gives ``quality="no_contact"``
    with a reason, never a pose.
    """
    st = settings or AlignSettings()
    base, reason = check_touch(depth_mm, normals, mask, gel_cfg)
    if base is None:
        return no_contact(stamp_ns, reason)
    try:
        prior = check_matrix4(prior_gel_T_obj, "prior_gel_T_obj")
    except ValueError as exc:
        return no_contact(stamp_ns, str(exc))
    aligner = Aligner(mesh, base, gel_cfg, st)
    if not aligner.levels[st.levels[0]].mask.any():
        return no_contact(stamp_ns, f"no contact: the mask vanishes at pyramid level {st.levels[0]}")
    search_mm = st.search_margin_mm if st.search else 0.0
    try:
        wide = aligner.renderer_near(prior, search_mm + st.model_margin_mm + st.crop_margin_mm)
        models = aligner.models(wide, prior, search_mm + st.model_margin_mm)
        starts = [prior]
        if st.search:
            # From the prior: slopes make the search blind to distance and tilt errors.
            peaks = shift_peaks(models[0], aligner.levels[st.levels[0]], search_mm, st.max_peaks)
            starts = [translate_in_gel(prior, pk.shift_mm) for pk in peaks]
        results: list[LevelResult] = []
        coarse_costs: list[float] = []
        for T in starts:
            res = aligner.refine(models, T, prior, coarse_costs)
            if res is not None and res.problem is not None:
                results.append(res)
        if not results:
            return no_contact(stamp_ns, "alignment failed: the mesh does not cover the contact from any start")
        ranked = rank_candidates([r.T for r in results], [r.cost for r in results], prior,
                                 tie_ratio=st.tie_ratio, tie_abs=st.tie_abs_mm2, max_candidates=st.max_candidates)
        best = next(r for r in results if r.T is ranked[0][0])
        if st.final_level is not None and st.final_level not in st.levels:
            # The leading candidate, once more at full detail with a map rendered at its own pose.
            fine = aligner.model_at(wide, best.T, st.final_level, 2 * st.max_step_mm)
            best = aligner.solve(fine, best.T, st.final_level, st.final_iterations)
            if best.problem is not None:
                best = aligner.keep_observed(fine, best, prior, st.final_level)
            ranked[0] = (best.T, ranked[0][1])
    except MeshError as exc:
        return no_contact(stamp_ns, f"the mesh is not under the contact near the prior: {exc}")
    log.debug("tactile %s: %d starts, %d renders", METHOD, len(starts), aligner.renders)
    return _measurement(stamp_ns, best, ranked, base, st, prior, gel_cfg)


def _measurement(stamp_ns: int, best: LevelResult, ranked, base: TouchMaps, st: AlignSettings,
                 prior: np.ndarray, gel_cfg: GelSightConfig) -> Tactile:
    lin, prob = best.lin, best.problem
    if prob is None or lin.hit_fraction < st.min_hit_fraction:
        return no_contact(stamp_ns, f"alignment failed: the mesh covers only {lin.hit_fraction:.0%} of the contact")
    turn_deg = float(np.degrees(np.linalg.norm(local(prior, best.T)[:3])))
    if turn_deg > st.max_turn_deg:
        return no_contact(stamp_ns, f"alignment diverged: {turn_deg:.1f}° from the prior (limit {st.max_turn_deg}°)")
    quality = quality_for_rank(prob.obs.rank)
    if quality == "no_contact":
        return no_contact(stamp_ns, f"under-constrained: only {prob.obs.rank} directions observed")
    rms = float(np.sqrt(np.mean(lin.r_d**2)))
    cands = [TactileCandidate(P, float(c)) for P, c in ranked]
    info = prob.obs.information_with_systematic(np.radians(gel_cfg.systematic_rot_deg),
                                                systematic_trans_cov(best.T, gel_cfg),
                                                pivot_m=contact_centroid_obj_m(base, best.T))
    return Tactile(stamp_ns, best.T, info, quality, base.area_mm2, rms, METHOD, cands)


def contact_centroid_obj_m(maps: TouchMaps, gel_T_obj: np.ndarray) -> np.ndarray:
    """The centroid of the measured contact surface in the object frame (m): what the reconstruction's
    systematic turn pivots about."""
    c_gel_m = 1e-3 * measured_points(maps)[0].mean(axis=0)
    return (inverse(gel_T_obj) @ np.r_[c_gel_m, 1.0])[:3]


def systematic_trans_cov(gel_T_obj: np.ndarray, gel_cfg: GelSightConfig) -> np.ndarray:
    """The reconstruction's systematic translation covariance (m²) in the tangent's axes (obj frame):
    ``systematic_trans_mm`` across the gel, ``systematic_depth_mm`` along its axis (the integrated depth's
    absolute level drifts most), rotated by gel_R_obj since a tangent step v moves the object by R·v."""
    R = gel_T_obj[:3, :3]
    gel_cov = np.diag([gel_cfg.systematic_trans_mm] * 2 + [gel_cfg.systematic_depth_mm]) ** 2 * 1e-6
    return R.T @ gel_cov @ R


def no_contact(stamp_ns: int, reason: str, method: str = METHOD) -> Tactile:
    log.info("tactile %s: no estimate (%s)", method, reason)
    return Tactile(stamp_ns, np.full((4, 4), np.nan), np.zeros((6, 6)), "no_contact", 0.0, float("nan"), method,
                   [], reason)
