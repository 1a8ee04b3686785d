"""Honest information for the paper's tactile alignment, so that its pose can become a factor.

The paper's aligner (``paper``) states no uncertainty and claims all six directions with a fixed, nominal
information: as the sequential baseline that is the paper's own behaviour, and what let flat touches drag
good estimates away. As a factor it needs the information the touch really carries at the pose it found.

That is the curvature of the contact's misfit at that pose: the improved aligner's contact-masked depth
and normal residuals (``heightmap``), whitened by their own robust scale and counted once per correlation
area (``align.Problem``), split into observed and unobserved directions (``info.observability``). What
the patch does not observe gets exactly zero information, and the reconstruction's systematic bias
(``gelsight.systematic_*``) bounds what it does observe, as for the improved alignment. The paper's cost
also compares the gel where it is not touched, so its minimum need not be the contact's: the Newton step
δ still left toward the contact's own minimum is added to the covariance of the observed directions
(ξ ~ N(0, C + δδᵀ)), so a pose the contact does not support is weighed as the distance it is off.
A pose that diverged from its prior, or whose contact the mesh does not cover, is no measurement (reason).
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np

from vtloc.frontends.core.errors import MeshError
from vtloc.frontends.core.measurements import Tactile, TactileCandidate
from vtloc.frontends.core.poses import skew
from vtloc.frontends.core.rig import GelSightConfig
from vtloc.frontends.tactile.align import (
    Aligner,
    AlignSettings,
    contact_centroid_obj_m,
    no_contact,
    systematic_trans_cov,
)
from vtloc.frontends.tactile.heightmap import linearize
from vtloc.frontends.tactile.info import Observability, local, quality_for_rank
from vtloc.frontends.tactile.inputs import check_touch

log = logging.getLogger(__name__)

METHOD = "paper"


def information_with_step(obs: Observability, sigma_rot_rad: float, trans_cov_m2: np.ndarray,
                          pivot_m: np.ndarray, step: np.ndarray) -> np.ndarray:
    """``Observability.information_with_systematic`` with the Newton step ``step`` (tangent [rad, m]) as
    one more error term: z = Aᵀξ, noise diag(1/λ) + Aᵀ (C_sys + δδᵀ) A. Zero along unobserved directions."""
    U = obs.observed_basis
    if U.shape[1] == 0:
        return np.zeros((6, 6))
    C = np.zeros((6, 6))
    C[:3, :3] = sigma_rot_rad**2 * np.eye(3)
    C[3:, 3:] = np.asarray(trans_cov_m2, dtype=np.float64).reshape(3, 3)
    P = np.eye(6)
    P[3:, :3] = skew(pivot_m)
    C = P @ C @ P.T + np.outer(step, step)
    A = obs.scale[:, None] * U
    C_z = np.diag(1.0 / obs.eigvals[obs.observed]) + A.T @ C @ A
    info = A @ np.linalg.solve(C_z, A.T)
    return 0.5 * (info + info.T)


def honest_paper(meas: Tactile, depth_mm, normals, mask, mesh, prior_gel_T_obj: np.ndarray,
                 gel_cfg: GelSightConfig, settings: AlignSettings | None = None) -> Tactile:
    """The paper's touch ``meas`` with honest, rank-aware information (see the module docstring), or a
    ``no_contact`` measurement naming why it cannot be trusted."""
    if not meas.valid:
        return meas
    st = settings or AlignSettings()
    base, reason = check_touch(depth_mm, normals, mask, gel_cfg)
    if base is None:
        return no_contact(meas.stamp_ns, reason, METHOD)
    T = meas.gel_T_obj
    turn_deg = float(np.degrees(np.linalg.norm(local(prior_gel_T_obj, T)[:3])))
    if turn_deg > st.max_turn_deg:
        return no_contact(meas.stamp_ns, f"the paper's alignment diverged: {turn_deg:.1f}° from its prior "
                                         f"(limit {st.max_turn_deg}°)", METHOD)
    level = st.levels[-1]
    aligner = Aligner(mesh, base, gel_cfg, dataclasses.replace(st, levels=(level,), iterations=(0,), final_level=None))
    try:
        renderer = aligner.renderer_near(T, 2 * st.max_step_mm + st.crop_margin_mm)
        model = aligner.model_at(renderer, T, level, 2 * st.max_step_mm)
    except MeshError as exc:
        return no_contact(meas.stamp_ns, f"the mesh is not under the contact at the paper's pose: {exc}", METHOD)
    pts, nrm = aligner.points[level]
    lin = linearize(model, T, pts, nrm)
    prob = aligner._problem(lin, level)
    if prob is None or lin.hit_fraction < st.min_hit_fraction:
        return no_contact(meas.stamp_ns, f"at the paper's pose the mesh covers only {lin.hit_fraction:.0%} of the "
                                         "contact", METHOD)
    quality = quality_for_rank(prob.obs.rank)
    if quality == "no_contact":
        return no_contact(meas.stamp_ns, f"the paper's touch observes only {prob.obs.rank} directions", METHOD)
    step = prob.obs.solve(prob.H_s, prob.g_s)
    info = information_with_step(prob.obs, np.radians(gel_cfg.systematic_rot_deg), systematic_trans_cov(T, gel_cfg),
                                 contact_centroid_obj_m(base, T), step)
    log.debug("tactile paper: rank %d, Newton step left %.3f mm / %.3f deg", prob.obs.rank,
              1e3 * np.linalg.norm(step[3:]), np.degrees(np.linalg.norm(step[:3])))
    return dataclasses.replace(meas, information=info, quality=quality,
                               candidates=[TactileCandidate(T, float(meas.residual))])
