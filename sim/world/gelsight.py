"""GelSight image synthesis from geometry, with the real optical calibration shipped in ``taxim``.

The pipeline, per frame:
1. the object's nearest surface in the gel frame (``frontends.gelsight.view``, orthographic, pixmm);
2. indentation where the surface is closer than the gel plane (z = gel_distance_mm);
3. the gel as a nonlinear spatial low-pass (Taxim's scheme): a pyramid of Gaussian blurs of the
   indentation, re-imposing the deeply pressed core after each level, so cliffs become slopes;
4. gradients → colour with Taxim's polynomial table (125×125 bins of gradient magnitude angle and
   direction, each a quadratic in pixel position), added to the real no-contact frame f0;
5. Gaussian noise (TACTO's σ = 7/255). No shadows.

The taxim files are BGR, and its ``grad_r`` table fits the blue channel; both are turned into RGB here,
once, when the tables are loaded. Everything else is RGB.
"""

from __future__ import annotations

import functools
import importlib.resources
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.core.records import GelSightFrame, GelSightTruth
from vtloc.frontends.core.rig import GelSightConfig

log = logging.getLogger(__name__)

TAXIM_NATIVE_PIXMM = 0.0295
TAXIM_NATIVE_WIDTH = 640
# Taxim's deformation pyramid and final blur (params.json, relative to a 640 px width), here in mm.
TAXIM_PYRAMID_MM = tuple(
    rel * TAXIM_NATIVE_WIDTH * TAXIM_NATIVE_PIXMM
    for rel in (0.04765625, 0.02421875, 0.0125, 0.00546875, 0.003125, 0.00171875)
)
TAXIM_FINAL_BLUR_MM = 0.003125 * TAXIM_NATIVE_WIDTH * TAXIM_NATIVE_PIXMM
TAXIM_CONTACT_SCALE = 0.4   # the core kept rigid is where the press exceeds this fraction of the deepest
DEFAULT_NOISE_STD = 7.0 / 255.0


def taxim_calib_dir() -> Path:
    """The real GelSight calibration folder of the installed ``taxim`` package."""
    return Path(str(importlib.resources.files("taxim"))) / "calib" / "gelsight"


@dataclass(frozen=True)
class OpticalModel:
    """Taxim's gradient → colour map over the real background, in RGB, as floats in [0, 1]."""

    poly: np.ndarray          # 3 × bins × bins × 6: per channel, per (magnitude, direction) bin, the quadratic
    background: np.ndarray    # H × W × 3 float32, the processed no-contact frame
    raw_background: np.ndarray  # H × W × 3 uint8, the no-contact frame as recorded (RGB)
    num_bins: int
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def shape(self) -> tuple[int, int]:
        return self.background.shape[:2]

    def shade(self, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
        """The colour change (H×W×3, in [0, 1] units) that surface gradients (gx, gy) cause."""
        h, w = gx.shape
        feats, flat = self._cached_maps(h, w)
        out = flat.copy()
        # Only deformed pixels need their own bin; the flat gel's colour is computed once per size.
        moving = (gx != 0) | (gy != 0)
        rows, cols = np.flatnonzero(moving.any(axis=1)), np.flatnonzero(moving.any(axis=0))
        if rows.size == 0:
            return out
        win = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
        wx, wy = gx[win], gy[win]
        mag = np.arctan(np.hypot(wx, wy))
        direction = np.arctan2(wy, wx)  # 0 where the gel is flat, as in Taxim
        nb = self.num_bins
        idx_mag = np.clip(np.floor(mag / (0.5 * np.pi / (nb - 1))).astype(np.int64), 0, nb - 1)
        idx_dir = np.clip(np.floor((direction + np.pi) / (2 * np.pi / (nb - 1))).astype(np.int64), 0, nb - 1)
        coeff = self._bin_major()[idx_mag * nb + idx_dir]                               # h' × w' × 6 × 3
        fw = feats[win]
        out[win] = sum(fw[..., k, None] * coeff[..., k, :] for k in range(6))  # einsum is 5× slower here
        return out

    def _bin_major(self) -> np.ndarray:
        if "bin_major" not in self._cache:
            nb = self.num_bins
            self._cache["bin_major"] = np.ascontiguousarray(
                self.poly.reshape(3, nb * nb, 6).transpose(1, 2, 0))                  # bins × 6 × 3
        return self._cache["bin_major"]

    def _cached_maps(self, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
        """Position features and the flat gel's colour change for an h × w image."""
        key = ("maps", h, w)
        if key not in self._cache:
            feats = _position_features(h, w, *self.shape)
            flat_bin = (self.num_bins - 1) // 2                 # direction 0 → the middle direction bin
            coeff = self.poly[:, 0, flat_bin]                   # 3 × 6
            self._cache[key] = (feats, (feats @ coeff.T).astype(np.float32))
        return self._cache[key]


def _position_features(h: int, w: int, native_h: int, native_w: int) -> np.ndarray:
    """Taxim's polynomial features [x², y², xy, x, y, 1] in native pixel units (x along columns)."""
    x = np.linspace(0, native_w, w + 1)[:-1]
    y = np.linspace(0, native_h, h + 1)[:-1]
    xx, yy = np.meshgrid(x, y)
    return np.stack([xx * xx, yy * yy, xx * yy, xx, yy, np.ones_like(xx)], axis=-1).astype(np.float32)


@functools.lru_cache(maxsize=4)
def load_optical_model(calib_dir: str | None = None, width: int = 640, height: int = 480) -> OpticalModel:
    """Load Taxim's polynomial table and background, resized to ``width`` × ``height`` if needed."""
    folder = Path(calib_dir) if calib_dir else taxim_calib_dir()
    try:
        poly = np.load(folder / "polycalib.npz")
        data = np.load(folder / "dataPack.npz", allow_pickle=False)
        params = json.loads((folder / "params.json").read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read the taxim calibration in {folder}: {exc}") from exc
    # BGR → RGB: Taxim's grad_b table drives red and grad_r drives blue.
    table = np.stack([poly["grad_b"], poly["grad_g"], poly["grad_r"]], axis=0) / 255.0
    raw_rgb = np.ascontiguousarray(data["f0"][..., ::-1])
    background = _process_background(raw_rgb.astype(np.float32) / 255.0, params["simulator"])
    if background.shape[:2] != (height, width):
        background = cv2.resize(background, (width, height), interpolation=cv2.INTER_LINEAR)
        raw_rgb = cv2.resize(raw_rgb, (width, height), interpolation=cv2.INTER_AREA)
    return OpticalModel(table.astype(np.float32), background, raw_rgb, int(poly["bins"]))


def _process_background(f0: np.ndarray, sim_params: dict) -> np.ndarray:
    """Taxim's denoised background: f0 mixed with a wide blur of itself.

    Taxim mixes where the blur differs from f0 by less than ``diff_threshold``; with f0 in [0, 1] and a
    threshold of 5 that holds everywhere, so the mix is applied everywhere.
    """
    h, w = f0.shape[:2]
    sx = sim_params["initial_frame_sigma_rel"][0] * w
    sy = sim_params["initial_frame_sigma_rel"][1] * h
    blurred = cv2.GaussianBlur(f0, (0, 0), sigmaX=sx, sigmaY=sy, borderType=cv2.BORDER_REFLECT_101)
    mix = sim_params["frame_mixing_percentage"]
    return (mix * blurred + (1.0 - mix) * f0).astype(np.float32)


def _blur(img: np.ndarray, sigma_px: float) -> np.ndarray:
    """Gaussian blur on Taxim's truncated kernel (cut where the weight falls under 1e-5).

    The truncation matters: the table's near-zero-gradient bins carry direction-dependent colour, so
    infinitely long blur tails would tint the whole frame. Taxim's kernel bounds the deformed area, and
    re-rendering the real presses matches them better with it.
    """
    half = np.sqrt(max(-2.0 * np.log(1e-5 * np.sqrt(2 * np.pi) * sigma_px), 1.0)) * sigma_px
    k = max(3, int(np.round(half)) // 2 * 2 + 1)
    return cv2.GaussianBlur(img, (k, k), sigmaX=sigma_px, sigmaY=sigma_px, borderType=cv2.BORDER_REFLECT_101)


def deform_gel(indentation: np.ndarray, pixmm: float, lowpass_mm=TAXIM_PYRAMID_MM,
               final_blur_mm: float = TAXIM_FINAL_BLUR_MM) -> np.ndarray:
    """The gel's deformation (mm toward the camera) under an object that indents it by ``indentation``.

    Taxim's nonlinear low-pass: the deeply pressed core (over 40 % of the deepest press) follows the
    object exactly; around it, a coarse-to-fine pyramid of blurs lets the gel slope away smoothly.
    """
    ind = np.asarray(indentation, dtype=np.float32)
    deepest = float(ind.max()) if ind.size else 0.0
    if deepest <= 0:
        return np.zeros_like(ind)
    core = ind > TAXIM_CONTACT_SCALE * deepest
    out = ind.copy()
    for sigma_mm in lowpass_mm:
        out = _blur(out, sigma_mm / pixmm)
        out[core] = ind[core]
    if final_blur_mm > 0:
        out = _blur(out, final_blur_mm / pixmm)
    return out


def surface_gradients(depth_mm: np.ndarray, pixmm: float) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference slopes (mm per mm) of a height map along columns (x) and rows (y)."""
    gy, gx = np.gradient(np.asarray(depth_mm, dtype=np.float32), float(pixmm))
    return gx, gy


def normals_from_gradients(gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """Unit normals in the gel frame, facing the sensor (n_z < 0), of a height map rising toward it."""
    n = np.stack([-gx, -gy, -np.ones_like(gx)], axis=-1)
    return (n / np.linalg.norm(n, axis=-1, keepdims=True)).astype(np.float32)


class GelSightSimulator:
    """Synthetic GelSight frames and their true contact geometry for one sensor configuration."""

    def __init__(self, gel_cfg: GelSightConfig, seed: int = 0, noise_std: float = DEFAULT_NOISE_STD,
                 lowpass_mm=TAXIM_PYRAMID_MM, final_blur_mm: float = TAXIM_FINAL_BLUR_MM,
                 calib_dir: str | None = None, brightness: float = 1.0):
        """``brightness``: the unit's LED gain against the calibration's (a real unit differs by a few %)."""
        if noise_std < 0:
            raise InputError(f"noise_std must be non-negative, got {noise_std}")
        if not 0.5 <= brightness <= 1.5:
            raise InputError(f"brightness must be in [0.5, 1.5], got {brightness}")
        self.brightness = float(brightness)
        self.cfg = gel_cfg
        self.seed = int(seed)
        self.noise_std = float(noise_std)
        self.lowpass_mm = tuple(float(s) for s in lowpass_mm)
        self.final_blur_mm = float(final_blur_mm)
        self.optics = load_optical_model(calib_dir, gel_cfg.width, gel_cfg.height)

    def _rng(self, stamp_ns: int) -> np.random.Generator:
        # Noise depends only on (seed, stamp), so a frame does not depend on the call order.
        return np.random.default_rng([self.seed, int(stamp_ns)])

    def _to_uint8(self, img: np.ndarray, stamp_ns: int) -> np.ndarray:
        if self.brightness != 1.0:
            img = img * self.brightness
        if self.noise_std > 0:
            img = img + self._rng(stamp_ns).normal(0.0, self.noise_std, img.shape).astype(np.float32)
        return np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)

    def background(self, stamp_ns: int) -> GelSightFrame:
        """A no-contact frame: the flat gel through the same optical model (the processed real background
        plus the table's colour for zero slope), plus noise."""
        h, w = self.cfg.height, self.cfg.width
        flat = self.optics.background + self.optics.shade(np.zeros((h, w), np.float32), np.zeros((h, w), np.float32))
        return GelSightFrame(stamp_ns, self._to_uint8(np.clip(flat, 0.0, 1.0), stamp_ns))

    def render_indentation(self, indentation_mm: np.ndarray, stamp_ns: int) -> tuple[GelSightFrame, GelSightTruth]:
        """A frame from the object's indentation map (mm toward the camera, 0 where it does not touch)."""
        ind = np.asarray(indentation_mm, dtype=np.float32)
        if ind.shape != (self.cfg.height, self.cfg.width) or not np.all(np.isfinite(ind)):
            raise InputError(f"indentation: expected a finite {self.cfg.height}x{self.cfg.width} map, got {ind.shape}")
        gel_mm = deform_gel(np.maximum(ind, 0.0), self.cfg.pixmm, self.lowpass_mm, self.final_blur_mm)
        gx, gy = surface_gradients(gel_mm, self.cfg.pixmm)
        img = self.optics.background + self.optics.shade(gx, gy)
        frame = GelSightFrame(stamp_ns, self._to_uint8(np.clip(img, 0.0, 1.0), stamp_ns))
        truth = GelSightTruth(stamp_ns, gel_mm, normals_from_gradients(gx, gy), ind > 0)
        return frame, truth

    def render(self, mesh, gel_T_obj: np.ndarray, stamp_ns: int) -> tuple[GelSightFrame, GelSightTruth]:
        """A frame of ``mesh`` (metres) at ``gel_T_obj`` (metres), pressed where it passes the gel plane."""
        from vtloc.frontends.gelsight.view import indentation_mm, render_gel_geometry

        geom = render_gel_geometry(mesh, gel_T_obj, self.cfg)
        return self.render_indentation(indentation_mm(geom.z_mm, self.cfg.gel_distance_mm), stamp_ns)


def sphere_indentation(shape: tuple[int, int], center_px: tuple[float, float], radius_mm: float,
                       press_mm: float, pixmm: float) -> np.ndarray:
    """Indentation (mm) of a ball of ``radius_mm`` centred over pixel ``center_px`` = (col, row), pressed
    ``press_mm`` past the gel plane."""
    h, w = shape
    v, u = np.mgrid[0:h, 0:w]
    rho2 = ((u - center_px[0]) ** 2 + (v - center_px[1]) ** 2) * pixmm * pixmm
    cap = np.sqrt(np.clip(radius_mm * radius_mm - rho2, 0.0, None)) - (radius_mm - press_mm)
    return np.where(rho2 < radius_mm * radius_mm, np.maximum(cap, 0.0), 0.0).astype(np.float32)


def press_depth_for_contact_radius(radius_mm: float, contact_radius_mm: float) -> float:
    """How deep a ball must be pressed for its contact circle to have ``contact_radius_mm``."""
    if not 0 < contact_radius_mm < radius_mm:
        raise InputError(f"contact radius {contact_radius_mm} mm must lie in (0, ball radius {radius_mm} mm)")
    return radius_mm - float(np.sqrt(radius_mm**2 - contact_radius_mm**2))
