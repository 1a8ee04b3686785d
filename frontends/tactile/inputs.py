"""Checked tactile maps and their pyramid, shared by both alignment forms.

The aligners take what the reconstruction produces: indentation ``depth_mm`` (H×W), sensor-facing unit
``normals`` (H×W×3, gel frame, n_z < 0) and a contact ``mask``. ``check_touch`` turns bad input into a
reason string instead of a pose; ``pyramid`` builds block-mean levels that line up with
``GelView.from_config(cfg, level)`` renders.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from vtloc.frontends.core.rig import GelSightConfig
from vtloc.frontends.gelsight.view import GelView, downsample

log = logging.getLogger(__name__)

MIN_CONTACT_MM2 = 0.5      # smaller touches carry too few pixels to say anything
MIN_PEAK_DEPTH_MM = 0.02   # shallower "contact" is reconstruction noise


@dataclass
class TouchMaps:
    """One pyramid level of a touch: measured maps and the gel view their pixels belong to."""

    depth_mm: np.ndarray      # H×W float64 indentation
    normals: np.ndarray       # H×W×3 float64, n_z < 0
    mask: np.ndarray          # H×W bool contact
    view: GelView
    level: int
    gel_distance_mm: float

    @property
    def z_mm(self) -> np.ndarray:
        """The measured object surface along +z in the gel frame."""
        return self.gel_distance_mm - self.depth_mm

    @property
    def area_mm2(self) -> float:
        return float(self.mask.sum()) * self.view.pixmm ** 2

    def bbox(self, pad: int = 0) -> tuple[int, int, int, int]:
        """(u0, v0, w, h) of the contact mask, padded and clipped to the view."""
        vs, us = np.nonzero(self.mask)
        u0, v0 = max(0, us.min() - pad), max(0, vs.min() - pad)
        u1, v1 = min(self.view.width, us.max() + 1 + pad), min(self.view.height, vs.max() + 1 + pad)
        return int(u0), int(v0), int(u1 - u0), int(v1 - v0)


def check_touch(depth_mm, normals, mask, gel_cfg: GelSightConfig) -> tuple[TouchMaps | None, str]:
    """Validated level-0 maps, or (None, reason) for input no pose should come from."""
    H, W = gel_cfg.height, gel_cfg.width
    depth = np.asarray(depth_mm, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    m = np.asarray(mask)
    if depth.shape != (H, W):
        return None, f"depth_mm: expected shape {(H, W)} from the rig, got {depth.shape}"
    if nrm.shape != (H, W, 3):
        return None, f"normals: expected shape {(H, W, 3)}, got {nrm.shape}"
    if m.shape != (H, W):
        return None, f"mask: expected shape {(H, W)}, got {m.shape}"
    m = m.astype(bool)
    if not np.all(np.isfinite(depth[m])) or not np.all(np.isfinite(nrm[m])):
        return None, "depth_mm/normals: non-finite values inside the contact mask"
    area = float(m.sum()) * gel_cfg.pixmm ** 2
    if area < MIN_CONTACT_MM2:
        return None, f"no contact: mask area {area:.3f} mm² is below {MIN_CONTACT_MM2} mm²"
    if float(depth[m].max()) < MIN_PEAK_DEPTH_MM:
        return None, f"no contact: peak indentation {depth[m].max():.4f} mm is below {MIN_PEAK_DEPTH_MM} mm"
    n_in = nrm[m]
    lengths = np.sqrt(np.einsum("ij,ij->i", n_in, n_in))
    if np.abs(lengths - 1.0).max() > 0.05:
        return None, f"normals: not unit vectors inside the mask (lengths {lengths.min():.3f}..{lengths.max():.3f})"
    if np.median(n_in[:, 2]) > 0:
        return None, "normals: they point away from the sensor (expected n_z < 0, the reconstruction's convention)"
    # Outside the mask only the pyramid's block means see these; copy only when something is non-finite.
    if not np.isfinite(depth).all():
        depth = np.where(np.isfinite(depth), depth, 0.0)
    if not np.isfinite(nrm).all():
        nrm = np.where(np.isfinite(nrm), nrm, np.array([0.0, 0.0, -1.0]))
    return TouchMaps(depth, nrm, m, GelView.from_config(gel_cfg), 0, gel_cfg.gel_distance_mm), ""


def at_level(base: TouchMaps, gel_cfg: GelSightConfig, level: int) -> TouchMaps:
    """Block means of the level-0 maps; a coarse pixel is in contact when most of its block is."""
    if level == 0:
        return base
    depth = downsample(base.depth_mm, level)
    nrm = downsample(base.normals, level)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=-1, keepdims=True), 1e-12)
    mask = downsample(base.mask.astype(np.float64), level) >= 0.5
    return TouchMaps(depth, nrm, mask, GelView.from_config(gel_cfg, level), level, base.gel_distance_mm)


def pyramid(base: TouchMaps, gel_cfg: GelSightConfig, levels) -> dict[int, TouchMaps]:
    return {lv: at_level(base, gel_cfg, lv) for lv in levels}
