"""GelSight colour → surface slope calibration from ball presses: a small MLP and a lookup table.

Both map per-pixel features to the gel's slope angles (atan gx, atan gy), where (gx, gy) are the slopes
(mm/mm) of the indentation (height toward the camera) along image columns and rows:
- ``"mlp"`` (the default): features (ΔRGB against the no-contact frame, x/W, y/H) through a 3×32 tanh
  network. Its prediction for ΔRGB = 0 at each position is subtracted, so the no-contact frame maps to
  zero slope exactly.
- ``"lut"``: a binned ΔRGB lookup table of the mean slope angles, position-independent, empty bins
  filled from their nearest filled neighbour; again the ΔRGB = 0 bin is subtracted.

Images are RGB uint8 here. Both are slightly blurred before differencing, against sensor and JPEG noise.
A calibration is tied to its resolution: applying it to another raises ``InputError``.
"""

from __future__ import annotations

import io
import logging
import threading
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.core.outputs import write_bytes
from vtloc.frontends.gelsight.mlp import MLP, fit_mlp
from vtloc.frontends.gelsight.presses import BallPresses

log = logging.getLogger(__name__)

DEFAULT_CALIBRATION = Path(__file__).parent / "data" / "gelsight_default_calibration.npz"
FORMAT_VERSION = 1
METHODS = ("mlp", "lut")
# Slopes are predicted as angles; an extrapolating model may approach 90°, whose tangent explodes into a
# spike of centimetres after integration. The calibration ball's steepest trained slope is ~70°.
MAX_SLOPE_ANGLE_RAD = np.deg2rad(75.0)


@dataclass
class LookupTable:
    """Mean slope angles per ΔRGB bin: ``table[i, j, k]`` for bin edges ``-span + step·(i, j, k)``."""

    table: np.ndarray        # B×B×B×2 float32
    span: float              # ΔRGB range covered, in [0, 1] units (±span)

    def lookup(self, delta: np.ndarray) -> np.ndarray:
        b = self.table.shape[0]
        idx = np.clip(np.floor((delta + self.span) / (2 * self.span) * b).astype(np.int64), 0, b - 1)
        return self.table[idx[..., 0], idx[..., 1], idx[..., 2]]


@dataclass
class GelCalibration:
    method: str
    width: int
    height: int
    smooth_px: float
    mlp: MLP | None = None
    lut: LookupTable | None = None
    meta: dict = field(default_factory=dict)
    _background_angles: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)
    _background_lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False, compare=False)

    def __post_init__(self):
        if self.method not in METHODS:
            raise InputError(f"calibration method must be one of {METHODS}, got {self.method!r}")
        if (self.method == "mlp" and self.mlp is None) or (self.method == "lut" and self.lut is None):
            raise InputError(f"calibration of method {self.method!r} lacks its model")

    @property
    def shape(self) -> tuple[int, int]:
        return self.height, self.width

    def check_shape(self, image: np.ndarray, what: str = "image") -> None:
        if np.asarray(image).shape[:2] != self.shape:
            raise InputError(f"{what} is {np.asarray(image).shape[1]}x{np.asarray(image).shape[0]}, but the "
                             f"calibration is for {self.width}x{self.height}")

    def delta_rgb(self, image: np.ndarray, background: np.ndarray) -> np.ndarray:
        """The smoothed colour change (H×W×3, [0, 1] units) of ``image`` against the no-contact frame."""
        self.check_shape(image)
        self.check_shape(background, "background")
        return _smooth(image, self.smooth_px) - _smooth(background, self.smooth_px)

    def angles(self, delta: np.ndarray, rows: np.ndarray | None = None, cols: np.ndarray | None = None):
        """Slope angles for ΔRGB samples ``delta`` (N×3) at pixels (rows, cols), background-corrected."""
        if self.method == "lut":
            return self.lut.lookup(delta) - self.lut.lookup(np.zeros((1, 3), np.float32))
        feats = np.column_stack([delta, cols / self.width, rows / self.height]).astype(np.float32)
        return self.mlp.predict(feats) - self._mlp_background[rows, cols]

    def warm(self, in_background: bool = False) -> None:
        """Compute the per-pixel background term now rather than at the first reconstruction (about 0.5 s
        at 640×480); with ``in_background``, on a thread, which the first reconstruction waits for."""
        if self.method != "mlp":
            return
        if in_background:
            threading.Thread(target=self._mlp_background_term, name="vtloc-gel-warm", daemon=True).start()
        else:
            self._mlp_background_term()

    @property
    def _mlp_background(self) -> np.ndarray:
        return self._mlp_background_term()

    def _mlp_background_term(self) -> np.ndarray:
        """The MLP's slope angles for the no-contact frame (ΔRGB = 0) at every pixel, computed once."""
        with self._background_lock:
            if self._background_angles is None:
                v, u = np.mgrid[0:self.height, 0:self.width]
                feats = np.column_stack([np.zeros((u.size, 3)), u.ravel() / self.width, v.ravel() / self.height])
                self._background_angles = self.mlp.predict(feats.astype(np.float32)).reshape(self.height, self.width, 2)
            return self._background_angles

    def gradients(self, image: np.ndarray, background: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Slopes (gx, gy), mm/mm along columns and rows, of the gel under ``image`` (RGB uint8)."""
        delta = self.delta_rgb(image, background)
        rows, cols = np.mgrid[0:self.height, 0:self.width]
        ang = self.angles(delta.reshape(-1, 3), rows.ravel(), cols.ravel()).reshape(self.height, self.width, 2)
        ang = np.clip(ang, -MAX_SLOPE_ANGLE_RAD, MAX_SLOPE_ANGLE_RAD)
        return np.tan(ang[..., 0]), np.tan(ang[..., 1])

    def save(self, path: str | Path, *, inputs: tuple = (), overwrite: bool = True) -> None:
        """Write the calibration (npz) through ``outputs.AtomicFile``: never onto one of ``inputs``, never
        half-written; ``overwrite=False`` refuses an existing file."""
        arrays = {"format_version": np.array(FORMAT_VERSION), "method": np.array(self.method),
                  "width": np.array(self.width), "height": np.array(self.height),
                  "smooth_px": np.array(self.smooth_px)}
        for k, val in self.meta.items():
            arrays[f"meta_{k}"] = np.asarray(val)
        if self.mlp is not None:
            arrays.update(self.mlp.to_arrays())
        if self.lut is not None:
            arrays.update({"lut_table": self.lut.table, "lut_span": np.array(self.lut.span)})
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        write_bytes(path, buf.getvalue(), inputs=inputs, overwrite=overwrite)


def _smooth(img: np.ndarray, sigma_px: float) -> np.ndarray:
    out = np.asarray(img, dtype=np.float32) / 255.0
    if sigma_px > 0:
        out = cv2.GaussianBlur(out, (0, 0), sigma_px, borderType=cv2.BORDER_REFLECT_101)
    return out


def load_calibration(path_or_default: str | Path = "default", expect_shape: tuple[int, int] | None = None,
                     method: str | None = None) -> GelCalibration:
    """Load a saved calibration; ``"default"`` is the shipped one, fitted on the 48 real presses.

    ``expect_shape`` = (height, width) rejects a calibration for another resolution at load. ``method``
    picks "mlp" or "lut" from a file that holds both (the default file does).
    """
    path = DEFAULT_CALIBRATION if str(path_or_default) == "default" else Path(path_or_default)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read GelSight calibration {path}: {exc}") from exc
    if int(arrays.get("format_version", -1)) != FORMAT_VERSION:
        raise InputError(f"{path}: not a vtloc GelSight calibration (format_version "
                         f"{arrays.get('format_version')}, expected {FORMAT_VERSION})")
    mlp = MLP.from_arrays(arrays) if "mlp_n_layers" in arrays else None
    lut = LookupTable(arrays["lut_table"].astype(np.float32), float(arrays["lut_span"])) if "lut_table" in arrays \
        else None
    meta = {k[5:]: arrays[k].item() if arrays[k].ndim == 0 else arrays[k] for k in arrays if k.startswith("meta_")}
    chosen = method or str(arrays["method"])
    calib = GelCalibration(chosen, int(arrays["width"]), int(arrays["height"]), float(arrays["smooth_px"]),
                           mlp, lut, meta)
    if expect_shape is not None and tuple(expect_shape) != calib.shape:
        raise InputError(f"{path}: calibration is for {calib.width}x{calib.height}, but the sensor is "
                         f"{expect_shape[1]}x{expect_shape[0]}")
    return calib


def calibration_for(gel_cfg) -> GelCalibration:
    """The calibration a rig's ``GelSightConfig`` points to ("default" or a path), checked against its size."""
    return load_calibration(gel_cfg.calibration, expect_shape=(gel_cfg.height, gel_cfg.width))


# --- fitting -----------------------------------------------------------------------------------------

def training_samples(presses: BallPresses, smooth_px: float = 1.0, n_inside: int = 2000, n_far: int = 500,
                     rim_margin_px: float = 2.0, far_factor: float = 1.6, seed: int = 0):
    """Features (ΔRGB, col, row) and slope-angle targets sampled from every press.

    Inside each contact circle (shrunk by ``rim_margin_px`` against annotation error) the targets are the
    ball's exact slopes; far outside it (beyond ``far_factor`` radii, past the gel's bulge) they are zero.
    """
    rng = np.random.default_rng(seed)
    bg = _smooth(presses.background, smooth_px)
    h, w = presses.shape
    v, u = np.mgrid[0:h, 0:w]
    deltas, rows, cols, targets = [], [], [], []
    for i in range(len(presses)):
        gx, gy, _, _ = presses.sphere_gradients(i)
        c, r = presses.centers_px[i], presses.radii_px[i]
        rho = np.hypot(u - c[0], v - c[1])
        inside = np.flatnonzero(rho.ravel() < r - rim_margin_px)
        far = np.flatnonzero(rho.ravel() > far_factor * r)
        pick = np.concatenate([rng.choice(inside, min(n_inside, inside.size), replace=False),
                               rng.choice(far, min(n_far, far.size), replace=False)])
        delta = (_smooth(presses.images[i], smooth_px) - bg).reshape(-1, 3)[pick]
        deltas.append(delta)
        rows.append(pick // w)
        cols.append(pick % w)
        targets.append(np.column_stack([np.arctan(gx.ravel()[pick]), np.arctan(gy.ravel()[pick])]))
    return np.concatenate(deltas), np.concatenate(rows), np.concatenate(cols), np.concatenate(targets)


def fit_calibration(presses: BallPresses, method: str = "mlp", seed: int = 0, smooth_px: float = 1.0,
                    hidden: tuple[int, ...] = (32, 32, 32), max_iter: int = 300, lut_bins: int = 32,
                    lut_span: float = 0.5, n_inside: int = 600, n_far: int = 150, both: bool = False,
                    source: str = "") -> GelCalibration:
    """Fit a calibration on ball presses. ``both`` also fits the other method into the same file."""
    if method not in METHODS:
        raise InputError(f"calibration method must be one of {METHODS}, got {method!r}")
    delta, rows, cols, targets = training_samples(presses, smooth_px, n_inside, n_far, seed=seed)
    h, w = presses.shape
    mlp = lut = None
    if method == "mlp" or both:
        feats = np.column_stack([delta, cols / w, rows / h])
        mlp = fit_mlp(feats, targets, hidden=hidden, seed=seed, max_iter=max_iter)
    if method == "lut" or both:
        lut = fit_lookup_table(delta, targets, lut_bins, lut_span)
    meta = {"n_presses": len(presses), "ball_radius_mm": presses.ball_radius_mm, "pixmm": presses.pixmm,
            "seed": seed, "source": source}
    return GelCalibration(method, w, h, smooth_px, mlp, lut, meta)


def fit_lookup_table(delta: np.ndarray, targets: np.ndarray, bins: int = 32, span: float = 0.5) -> LookupTable:
    """Mean target per ΔRGB bin; empty bins take their nearest filled bin's value."""
    idx = np.clip(np.floor((delta + span) / (2 * span) * bins).astype(np.int64), 0, bins - 1)
    flat = np.ravel_multi_index((idx[:, 0], idx[:, 1], idx[:, 2]), (bins,) * 3)
    counts = np.bincount(flat, minlength=bins**3)
    table = np.zeros((bins**3, 2), np.float64)
    for k in range(2):
        table[:, k] = np.bincount(flat, weights=targets[:, k], minlength=bins**3)
    filled = counts > 0
    table[filled] /= counts[filled, None]
    table = table.reshape(bins, bins, bins, 2)
    empty = ~filled.reshape(bins, bins, bins)
    if empty.any():
        nearest = ndimage.distance_transform_edt(empty, return_distances=False, return_indices=True)
        table = table[nearest[0], nearest[1], nearest[2]]
    return LookupTable(table.astype(np.float32), float(span))
