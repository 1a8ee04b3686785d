"""The paper's tactile alignment, faithfully (Chaudhury et al. 2022, Eq. 4): the baseline.

E_gs(ζ) = Σ_{i=1..5} [ mean|D_S^i − D_R^i(ζ)| + mean(1 − ⟨N_S^i, N_R^i(ζ)⟩) ]

over a 5-level pyramid (block means) of the measured depth and normal maps, with D_R and N_R rendered
from the mesh through the GelSight viewport at ζ. The contact condition is relaxed as in the paper:
everything in view is rendered and compared, also where the gel is not touched (D_R = gel_distance − z
wherever the mesh is in view, 0 elsewhere, without clipping). ζ starts at the vision prior and follows
gradient descent with central finite differences over the six tangent directions, with a backtracking
step. The paper states no uncertainty: the measurement claims the full six directions with a fixed,
nominal information, which is exactly the behaviour that let flat touches drag good estimates away.
Means are used per level (the paper's sums, divided by the pixel count) so that levels weigh alike.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from vtloc.frontends.core.errors import MeshError
from vtloc.frontends.core.measurements import Tactile, TactileCandidate
from vtloc.frontends.core.poses import check_matrix4
from vtloc.frontends.core.rig import GelSightConfig
from vtloc.frontends.gelsight.view import GelRenderer, GelView, crop_to_view
from vtloc.frontends.tactile.align import no_contact
from vtloc.frontends.tactile.info import retract, tangent_scale
from vtloc.frontends.tactile.inputs import TouchMaps, at_level, check_touch

log = logging.getLogger(__name__)

METHOD = "paper"
SENSOR_FACING = np.array([0.0, 0.0, -1.0])


@dataclass(frozen=True)
class PaperSettings:
    levels: tuple[int, ...] = (0, 1, 2, 3, 4)
    max_iterations: int = 40
    fd_step_mm: float = 0.02        # central differences, scaled tangent (mm at the contact's lever)
    initial_step_mm: float = 0.5
    min_step_mm: float = 2e-3
    lever_mm: float = 5.0
    mesh_margin_mm: float = 10.0    # faces farther than this outside the field are never seen
    nominal_sigma_mm: float = 0.1   # the fixed information the paper's result is given
    nominal_sigma_deg: float = 0.3


def paper_cost(renderer: GelRenderer, T: np.ndarray, pyramid: dict[int, TouchMaps], gel_cfg: GelSightConfig) -> float:
    """Eq. 4 at pose T (one full-field render per pyramid level)."""
    total = 0.0
    for lv, maps in pyramid.items():
        geo = renderer.render(T, GelView.from_config(gel_cfg, lv))
        d_r = np.where(geo.hit, gel_cfg.gel_distance_mm - np.nan_to_num(geo.z_mm), 0.0)
        n_r = np.where(geo.hit[..., None], np.nan_to_num(geo.normals), SENSOR_FACING)
        total += float(np.mean(np.abs(maps.depth_mm - d_r)))
        total += float(np.mean(1.0 - np.sum(maps.normals * n_r, axis=-1)))
    return total


def align_paper(depth_mm, normals, mask, mesh, prior_gel_T_obj, gel_cfg: GelSightConfig, stamp_ns: int = 0,
                settings: PaperSettings | None = None) -> Tactile:
    """The paper's alignment from the vision prior; same inputs and output type as ``align.align``."""
    st = settings or PaperSettings()
    base, reason = check_touch(depth_mm, normals, mask, gel_cfg)
    if base is None:
        return no_contact(stamp_ns, reason, METHOD)
    try:
        T = check_matrix4(prior_gel_T_obj, "prior_gel_T_obj")
        full = GelView.from_config(gel_cfg)
        renderer = GelRenderer(crop_to_view(mesh, T, full, st.mesh_margin_mm))
    except (ValueError, MeshError) as exc:
        return no_contact(stamp_ns, str(exc), METHOD)
    pyramid = {lv: at_level(base, gel_cfg, lv) for lv in st.levels}
    S = tangent_scale(st.lever_mm)
    h = st.fd_step_mm
    cost = paper_cost(renderer, T, pyramid, gel_cfg)
    step = st.initial_step_mm
    for _ in range(st.max_iterations):
        grad = np.zeros(6)
        for k in range(6):
            e = np.zeros(6)
            e[k] = h / S[k]
            grad[k] = (paper_cost(renderer, retract(T, e), pyramid, gel_cfg)
                       - paper_cost(renderer, retract(T, -e), pyramid, gel_cfg)) / (2 * h)
        gnorm = float(np.linalg.norm(grad))
        if gnorm < 1e-12:
            break
        # Backtracking along the steepest descent direction in the scaled tangent.
        while step >= st.min_step_mm:
            T_try = retract(T, -(step / gnorm) * grad / S)
            c_try = paper_cost(renderer, T_try, pyramid, gel_cfg)
            if c_try < cost:
                T, cost, step = T_try, c_try, step * 1.5
                break
            step *= 0.5
        else:
            break
    information = np.diag([*(np.full(3, np.radians(st.nominal_sigma_deg) ** -2)),
                           *(np.full(3, (st.nominal_sigma_mm / 1000.0) ** -2))])
    log.debug("tactile %s: cost %.4f", METHOD, cost)
    return Tactile(stamp_ns, T, information, "textured", base.area_mm2, cost, METHOD, [TactileCandidate(T, cost)])
