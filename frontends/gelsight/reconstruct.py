"""GelSight reconstruction: raw image → ΔRGB → slopes → normals → height, with a contact mask.

Conventions (shared with ``view`` and the aligners):
- ``depth_mm`` is the gel's indentation, mm toward the camera (the gel-frame surface is at
  z = gel_distance_mm − depth_mm); ~0 where nothing presses.
- ``gx``, ``gy`` are its slopes (mm/mm) along image columns (+x) and rows (+y).
- ``normals`` are unit vectors in the gel frame pointing back toward the sensor (n_z < 0):
  n ∝ (−gx, −gy, −1), i.e. the usual GelSight (−gx, −gy, 1) with z flipped from "toward the camera" to
  the gel frame's +z.

Bad input never gives a bogus map: a wrong frame size, a saturated image or an image with no contact
returns ``valid=False`` with a ``reason`` (``no_contact: ...`` for the last), zero depth and an empty mask.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.gelsight import poisson
from vtloc.frontends.gelsight.calibration import GelCalibration

log = logging.getLogger(__name__)

SATURATION_LIMIT = 0.02     # more than this share of newly clipped pixels makes the slopes unreadable


@dataclass
class Reconstruction:
    depth_mm: np.ndarray          # H×W float32, indentation toward the camera
    normals: np.ndarray           # H×W×3 float32, gel frame, n_z < 0
    mask: np.ndarray              # H×W bool, in contact
    gx: np.ndarray                # H×W float32, slope along columns
    gy: np.ndarray                # H×W float32, slope along rows
    pixmm: float
    valid: bool = True
    reason: str = ""
    marker_mask: np.ndarray | None = None

    @property
    def in_contact(self) -> bool:
        return self.valid and bool(self.mask.any())

    @property
    def contact_area_mm2(self) -> float:
        return float(self.mask.sum()) * self.pixmm**2

    @classmethod
    def invalid(cls, shape: tuple[int, int], pixmm: float, reason: str) -> Reconstruction:
        h, w = shape
        z = np.zeros((h, w), np.float32)
        n = np.zeros((h, w, 3), np.float32)
        n[..., 2] = -1.0
        log.info("GelSight reconstruction invalid: %s", reason)
        return cls(z, n, np.zeros((h, w), bool), z.copy(), z.copy(), pixmm, False, reason)


def departure_dn(image: np.ndarray, background: np.ndarray) -> float:
    """How far a GelSight frame departs from its no-contact background: the mean absolute colour change
    (0–255 scale) over the most changed 5 % of pixels, so a small contact is not averaged away."""
    diff = np.abs(np.asarray(image, np.float32) - np.asarray(background, np.float32)).mean(axis=2).ravel()
    k = max(1, diff.size // 20)
    return float(np.partition(diff, -k)[-k:].mean())


def normals_from_slopes(gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    n = np.stack([-gx, -gy, -np.ones_like(gx)], axis=-1).astype(np.float32)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def detect_markers(image: np.ndarray, threshold: float = 30.0, size_px: int = 15) -> np.ndarray:
    """Dark dots smaller than ``size_px`` (gel markers), by a morphological black-hat on grey."""
    grey = cv2.cvtColor(np.asarray(image, np.uint8), cv2.COLOR_RGB2GRAY)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size_px, size_px))
    blackhat = cv2.morphologyEx(grey, cv2.MORPH_BLACKHAT, kernel)
    mask = (blackhat > threshold).astype(np.uint8)
    return cv2.dilate(mask, np.ones((3, 3), np.uint8)).astype(bool)


def remove_markers(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Fill masked marker pixels from their surroundings (Telea inpainting)."""
    if not mask.any():
        return image
    return cv2.inpaint(np.ascontiguousarray(image), mask.astype(np.uint8), 5, cv2.INPAINT_TELEA)


def _check_image(img, what: str) -> np.ndarray | str:
    arr = np.asarray(img)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
        return f"{what}: expected an HxWx3 uint8 RGB image, got {arr.dtype} {arr.shape}"
    return arr


def _saturated_share(img: np.ndarray) -> float:
    return float(((img >= 254) | (img <= 1)).any(axis=-1).mean())


def contact_mask(depth_mm: np.ndarray, min_depth_mm: float = 0.03, peak_fraction: float = 0.3,
                 min_area_px: int = 50) -> np.ndarray:
    """Where the gel is pressed: deeper than both ``min_depth_mm`` and ``peak_fraction`` of the deepest
    point, cleaned of specks and holes, keeping regions of at least ``min_area_px``.

    The gel's skirt around a contact slopes down from the contact edge, so a low threshold takes the
    skirt in; 0.3 of the peak matched the simulated contact best (IoU 0.8–0.9 on balls and a punch)."""
    # The peak of the map opened over 5×5 px: a few-pixel spike must not set the threshold.
    peak = float(cv2.morphologyEx(depth_mm.astype(np.float32), cv2.MORPH_OPEN, np.ones((5, 5), np.uint8)).max())
    if peak < min_depth_mm:
        return np.zeros(depth_mm.shape, bool)
    raw = (depth_mm > max(min_depth_mm, peak_fraction * peak)).astype(np.uint8)
    raw = cv2.morphologyEx(raw, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(raw)
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_area_px
    mask = keep[labels]
    # Fill holes: background pixels not connected to the border.
    inv = (~mask).astype(np.uint8)
    _, lab2 = cv2.connectedComponents(inv)
    border = np.unique(np.concatenate([lab2[0], lab2[-1], lab2[:, 0], lab2[:, -1]]))
    holes = (inv > 0) & ~np.isin(lab2, border)
    return mask | holes


def reconstruct(image, background, calib: GelCalibration, pixmm: float, method: str = "dst",
                markers: bool = False, min_depth_mm: float = 0.03, peak_fraction: float = 0.3,
                min_area_px: int = 50) -> Reconstruction:
    """Depth, normals and contact mask of the gel under ``image`` (RGB uint8), against its no-contact
    ``background``, through ``calib``; ``pixmm`` mm per pixel. ``markers`` masks and fills gel markers."""
    if not pixmm > 0:
        raise InputError(f"pixmm must be positive, got {pixmm}")
    img = _check_image(image, "GelSight image")
    shape = np.asarray(image).shape[:2] if np.asarray(image).ndim >= 2 else calib.shape
    if isinstance(img, str):
        return Reconstruction.invalid(calib.shape, pixmm, img)
    bg = _check_image(background, "GelSight background")
    if isinstance(bg, str):
        return Reconstruction.invalid(shape, pixmm, bg)
    if img.shape[:2] != calib.shape:
        return Reconstruction.invalid(shape, pixmm, f"frame size {img.shape[1]}x{img.shape[0]} does not match the "
                                                    f"calibration's {calib.width}x{calib.height}")
    if bg.shape != img.shape:
        return Reconstruction.invalid(shape, pixmm, f"background {bg.shape} and image {img.shape} differ in size")
    clipped = _saturated_share(img) - _saturated_share(bg)
    if clipped > SATURATION_LIMIT:
        return Reconstruction.invalid(shape, pixmm, f"saturated: {100 * clipped:.1f}% of pixels newly clipped "
                                                    f"(limit {100 * SATURATION_LIMIT:.0f}%)")
    if np.array_equal(img, bg):
        return Reconstruction.invalid(shape, pixmm, "no_contact: the image is identical to the background")
    marker_mask = None
    if markers:
        marker_mask = detect_markers(img) | detect_markers(bg)
        img, bg = remove_markers(img, marker_mask), remove_markers(bg, marker_mask)
    gx, gy = calib.gradients(img, bg)
    depth = poisson.integrate(gx, gy, method=method, spacing=pixmm).astype(np.float32)
    mask = contact_mask(depth, min_depth_mm, peak_fraction, min_area_px)
    rec = Reconstruction(depth, normals_from_slopes(gx, gy), mask, gx.astype(np.float32), gy.astype(np.float32),
                         pixmm, marker_mask=marker_mask)
    if not mask.any():
        rec.valid = False
        rec.reason = f"no_contact: deepest point {float(depth.max()):.3f} mm, no region over {min_area_px} px"
    return rec
