"""In-plane search for tactile alignment: where could the measured relief sit on the mesh?

Gauss-Newton on a height map has a basin of about a quarter of the relief's wavelength, smaller than
the vision prior's few mm. So, at a coarse level, the measured surface slopes (from the normals; a tilt
only offsets them) are matched against the rendered slopes of a window larger than the contact, by
masked zero-mean normalized cross-correlation. Its peaks are in-plane shifts to refine. On repetitive texture they
come one period apart; all of them are kept as candidates, and the estimator picks the one that agrees
with vision. On flat or ridge-like relief the correlation is flat along the unobserved directions;
the aligner removes that part of every shift afterwards.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter
from scipy.signal import fftconvolve

from vtloc.frontends.core.poses import pose_distance_m_rad
from vtloc.frontends.tactile.heightmap import HeightModel
from vtloc.frontends.tactile.inputs import TouchMaps

log = logging.getLogger(__name__)

MIN_RELIEF_SLOPE = 0.01   # below this slope std the patch has no texture to search with


@dataclass
class ShiftPeak:
    shift_mm: np.ndarray     # (dx, dy): move the object by this in the gel frame
    score: float             # normalized cross-correlation


def slopes(normals: np.ndarray) -> np.ndarray:
    """∂z/∂x and ∂z/∂y (H×W×2) of the surface with sensor-facing ``normals``; 0 where undefined."""
    n = np.nan_to_num(np.asarray(normals, dtype=np.float64))
    nz = np.where(n[..., 2] < -0.2, n[..., 2], -1.0)
    return np.stack([-n[..., 0] / nz, -n[..., 1] / nz], axis=-1) * (n[..., 2:3] < -0.2)


def masked_ncc(image: np.ndarray, template: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Zero-mean normalized cross-correlation of a masked multi-channel template at every valid offset.

    Means are taken under the mask at each offset, so a constant slope (a tilt) does not count.
    """
    m = mask.astype(np.float64)
    n = m.sum()
    num = 0.0
    den_i = 0.0
    den_t = 0.0
    flip = (slice(None, None, -1), slice(None, None, -1))
    for c in range(template.shape[-1]):
        t = template[..., c]
        t0 = (t - (t * m).sum() / n) * m
        img = image[..., c]
        num = num + fftconvolve(img, t0[flip], mode="valid")
        s1 = fftconvolve(img, m[flip], mode="valid")
        s2 = fftconvolve(img * img, m[flip], mode="valid")
        den_i = den_i + np.maximum(s2 - s1 * s1 / n, 0.0)
        den_t = den_t + (t0 * t0).sum()
    return num / np.sqrt(np.maximum(den_i * den_t, 1e-18))


def shift_peaks(model: HeightModel, maps: TouchMaps, margin_mm: float,
                max_peaks: int = 7, max_best: int = 3, min_score: float = 0.3, score_window: float = 0.25,
                nms_mm: float = 0.6) -> list[ShiftPeak]:
    """In-plane shifts of the model's pose at which the mesh's relief matches the measured one.

    Of the peaks within ``score_window`` of the best, the ``max_best`` highest and then those nearest the
    prior are returned, ``max_peaks`` in all.

    Matches surface slopes (from the normals), which distance and tilt errors barely change. Always
    includes the zero shift (the prior itself); returns only it when the patch has no relief.
    """
    zero = ShiftPeak(np.zeros(2), float("nan"))
    u0, v0, w, h = maps.bbox()
    p = maps.view.pixmm
    sl = (slice(v0, v0 + h), slice(u0, u0 + w))
    m = maps.mask[sl]
    tmpl = slopes(maps.normals[sl]) * m[..., None]
    if tmpl[m].std(axis=0).max() < MIN_RELIEF_SLOPE:
        return [zero]
    # Where the contact box's top-left pixel sits in the model's view (same pixel grid).
    crop = maps.view.crop(u0, v0, w, h)
    mv = model.view
    du = (crop.cx_mm - (w - 1) / 2 * p - (mv.cx_mm - (mv.width - 1) / 2 * mv.pixmm)) / p
    dv = (crop.cy_mm - (h - 1) / 2 * p - (mv.cy_mm - (mv.height - 1) / 2 * mv.pixmm)) / p
    Mu, Mv = round(du), round(dv)
    if abs(mv.pixmm - p) > 1e-9 * p or abs(du - Mu) > 1e-6 or abs(dv - Mv) > 1e-6 or min(Mu, Mv) < 0:
        raise ValueError("shift_peaks: the model must contain the contact box on the same pixel grid")
    score = masked_ncc(slopes(model.N), tmpl, m)
    score = np.nan_to_num(score, nan=-1.0, posinf=-1.0, neginf=-1.0)
    best = float(score.max())
    nms = max(1, round(nms_mm / p))
    is_peak = (score == maximum_filter(score, size=2 * nms + 1)) & (score >= max(min_score, best - score_window))
    bs, as_ = np.nonzero(is_peak)
    # Near-equal peaks (repetitive texture) are all plausible: keep the best few and those nearest the prior.
    by_score = list(np.argsort(-score[bs, as_])[:max_best])
    nearest = [k for k in np.argsort(np.hypot(as_ - Mu, bs - Mv)) if k not in by_score][: max_peaks - len(by_score)]
    peaks = [zero]
    for k in by_score + nearest:
        # Template pixel x matches image pixel x + d; the object must move by −d to line up.
        d_mm = np.array([as_[k] - Mu, bs[k] - Mv], dtype=np.float64) * p
        if np.linalg.norm(d_mm) > 1e-9:
            peaks.append(ShiftPeak(-d_mm, float(score[bs[k], as_[k]])))
    log.debug("shift search: best NCC %.3f, %d peaks", best, len(peaks) - 1)
    return peaks


def translate_in_gel(gel_T_obj: np.ndarray, shift_mm: np.ndarray) -> np.ndarray:
    """The pose moved by (dx, dy) mm along the gel frame's x and y."""
    out = np.array(gel_T_obj, dtype=np.float64)
    out[:2, 3] += np.asarray(shift_mm, dtype=np.float64) / 1000.0
    return out


def rank_candidates(poses: list[np.ndarray], costs: list[float], prior: np.ndarray, *, tie_ratio: float = 1.5,
                    tie_abs: float = 1e-4, max_candidates: int = 5, same_mm: float = 0.25, same_deg: float = 0.5
                    ) -> list[tuple[np.ndarray, float]]:
    """Distinct minima, the best first. Minima within ``tie_ratio`` of the best cost, or ``tie_abs`` above
    it (fits at the noise floor differ by noise alone), are equally good fits (repetitive texture); among
    those the one nearest the prior leads. Worse minima are dropped."""
    items = sorted(zip(poses, costs), key=lambda pc: pc[1])
    if not items:
        return []
    best = items[0][1]
    ties = [pc for pc in items if pc[1] <= max(tie_ratio * best, best + tie_abs)]
    distinct: list[tuple[np.ndarray, float]] = []
    for T, c in ties:
        if all(not _same(T, U, same_mm, same_deg) for U, _ in distinct):
            distinct.append((T, c))

    def prior_distance(pc):
        dt, dr = pose_distance_m_rad(prior, pc[0])
        return dt * 1000.0 + np.degrees(dr)

    distinct.sort(key=prior_distance)
    return distinct[:max_candidates]


def _same(A, B, same_mm, same_deg) -> bool:
    dt, dr = pose_distance_m_rad(A, B)
    return dt * 1000.0 < same_mm and np.degrees(dr) < same_deg
