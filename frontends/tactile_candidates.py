"""In-plane search for tactile alignment: where could the measured relief sit on the mesh? (DESIGN §5.4)

Gauss-Newton on a height map has a basin of about a quarter of the relief's wavelength, smaller than
the vision prior's few mm. So, at a coarse level, the high-passed measured height (tilt and distance
removed) is matched against the high-passed rendered height of a window larger than the contact, by
masked normalized cross-correlation. Its peaks are in-plane shifts to refine. On repetitive texture they
come one period apart; all of them are kept as candidates, and the estimator picks the one that agrees
with vision (§6.3). On flat or ridge-like relief the correlation is flat along the unobserved directions;
the aligner removes that part of every shift afterwards.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter, maximum_filter

from .gel_render import GelRenderer, GelView
from .tactile_inputs import TouchMaps

log = logging.getLogger(__name__)

HIGHPASS_SIGMA_MM = 1.0
MIN_RELIEF_MM = 0.01     # below this high-passed std the patch has no texture to search with


@dataclass
class ShiftPeak:
    shift_mm: np.ndarray     # (dx, dy): move the object by this in the gel frame
    score: float             # normalized cross-correlation


def highpass(z: np.ndarray, weight: np.ndarray, sigma_px: float) -> np.ndarray:
    """z minus its weighted Gaussian mean (normalized convolution): removes distance and tilt."""
    w = weight.astype(np.float64)
    zf = np.where(w > 0, z, 0.0)
    num = gaussian_filter(zf * w, sigma_px, mode="constant")
    den = gaussian_filter(w, sigma_px, mode="constant")
    out = np.where(den > 1e-6, zf - num / np.maximum(den, 1e-6), 0.0)
    return out * (w > 0)


def shift_peaks(renderer: GelRenderer, gel_T_obj: np.ndarray, maps: TouchMaps, margin_mm: float,
                max_peaks: int = 6, min_score: float = 0.3, score_window: float = 0.25,
                nms_mm: float = 0.6) -> list[ShiftPeak]:
    """In-plane shifts of ``gel_T_obj`` at which the mesh's relief matches the measured one, best first.

    Always includes the zero shift (the prior itself); returns only it when the patch has no relief.
    """
    zero = ShiftPeak(np.zeros(2), float("nan"))
    u0, v0, w, h = maps.bbox()
    p = maps.view.pixmm
    sigma_px = HIGHPASS_SIGMA_MM / p
    sl = (slice(v0, v0 + h), slice(u0, u0 + w))
    m = maps.mask[sl]
    tmpl = highpass(maps.z_mm[sl], m, sigma_px)
    if tmpl[m].std() < MIN_RELIEF_MM:
        return [zero]
    M = int(np.ceil(margin_mm / p))
    crop = maps.view.crop(u0, v0, w, h)
    ext = GelView(w + 2 * M, h + 2 * M, p, crop.cx_mm, crop.cy_mm)
    geo = renderer.render(gel_T_obj, ext)
    img = highpass(np.nan_to_num(geo.z_mm.astype(np.float64)), geo.hit, sigma_px)
    score = cv2.matchTemplate(img.astype(np.float32), tmpl.astype(np.float32), cv2.TM_CCORR_NORMED,
                              mask=m.astype(np.float32))
    score = np.nan_to_num(score, nan=-1.0, posinf=-1.0, neginf=-1.0)
    best = float(score.max())
    nms = max(1, round(nms_mm / p))
    is_peak = (score == maximum_filter(score, size=2 * nms + 1)) & (score >= max(min_score, best - score_window))
    bs, as_ = np.nonzero(is_peak)
    order = np.argsort(-score[bs, as_])
    peaks = [zero]
    for k in order[:max_peaks]:
        # Template pixel x matches image pixel x + d; the object must move by −d to line up.
        d_mm = np.array([as_[k] - M, bs[k] - M], dtype=np.float64) * p
        peaks.append(ShiftPeak(-d_mm, float(score[bs[k], as_[k]])))
    log.debug("shift search: best NCC %.3f, %d peaks", best, len(peaks) - 1)
    return peaks


def translate_in_gel(gel_T_obj: np.ndarray, shift_mm: np.ndarray) -> np.ndarray:
    """The pose moved by (dx, dy) mm along the gel frame's x and y."""
    out = np.array(gel_T_obj, dtype=np.float64)
    out[:2, 3] += np.asarray(shift_mm, dtype=np.float64) / 1000.0
    return out


def rank_candidates(poses: list[np.ndarray], costs: list[float], prior: np.ndarray, *, tie_ratio: float = 1.5,
                    max_candidates: int = 5, same_mm: float = 0.25, same_deg: float = 0.5
                    ) -> list[tuple[np.ndarray, float]]:
    """Distinct minima, the best first. Minima within ``tie_ratio`` of the best cost are equally good fits
    (repetitive texture); among those the one nearest the prior leads. Worse minima are dropped."""
    from .poses import pose_error

    items = sorted(zip(poses, costs), key=lambda pc: pc[1])
    if not items:
        return []
    best = items[0][1]
    ties = [pc for pc in items if pc[1] <= tie_ratio * best + 1e-12]
    distinct: list[tuple[np.ndarray, float]] = []
    for T, c in ties:
        if all(not _same(T, U, same_mm, same_deg, pose_error) for U, _ in distinct):
            distinct.append((T, c))

    def prior_distance(pc):
        dt, dr = pose_error(prior, pc[0])
        return dt * 1000.0 + np.degrees(dr)

    distinct.sort(key=prior_distance)
    return distinct[:max_candidates]


def _same(A, B, same_mm, same_deg, pose_error) -> bool:
    dt, dr = pose_error(A, B)
    return dt * 1000.0 < same_mm and np.degrees(dr) < same_deg
