"""Ball-press calibration data: the images, their contact circles and the sphere's exact gradients.

Two sources are read:
- a dataPack-style npz (Taxim's format): ``f0`` (the no-contact frame), ``imgs`` (N×H×W×3), and
  ``touch_center`` (N×2, as (col, row)) and ``touch_radius`` (N, px). Its images are BGR, as Taxim's are;
  pass ``bgr=False`` for an RGB pack.
- a folder of images (read with OpenCV, so BGR, converted here) with a ``circles.csv`` of
  ``image,col,row,radius_px`` rows (a header line is allowed) and a ``background.png`` / ``.jpg``
  no-contact frame. A circle with a radius of 0 or less is detected from the image instead.
"""

from __future__ import annotations

import csv
import logging
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage

from vtloc.frontends.core.errors import InputError

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


@dataclass
class BallPresses:
    """N presses of a ball of ``ball_radius_mm`` on one sensor, in RGB, with contact circles in pixels."""

    images: np.ndarray          # N×H×W×3 uint8 RGB
    background: np.ndarray      # H×W×3 uint8 RGB, the no-contact frame
    centers_px: np.ndarray      # N×2 float, (col, row)
    radii_px: np.ndarray        # N float, contact radius
    ball_radius_mm: float
    pixmm: float

    def __post_init__(self):
        n = len(self.images)
        if self.images.ndim != 4 or self.images.shape[1:] != self.background.shape or self.images.shape[-1] != 3:
            raise InputError(f"presses: images {self.images.shape} and background {self.background.shape} disagree")
        if self.centers_px.shape != (n, 2) or self.radii_px.shape != (n,):
            raise InputError(f"presses: need {n} centres and radii, got {self.centers_px.shape}, {self.radii_px.shape}")
        if not (self.ball_radius_mm > 0 and self.pixmm > 0):
            raise InputError(f"presses: ball radius {self.ball_radius_mm} mm and pixmm {self.pixmm} must be positive")
        contact_mm = self.radii_px * self.pixmm
        if np.any(contact_mm <= 0) or np.any(contact_mm >= self.ball_radius_mm):
            bad = np.flatnonzero((contact_mm <= 0) | (contact_mm >= self.ball_radius_mm))
            raise InputError(
                f"presses {bad.tolist()}: contact radius must lie inside (0, {self.ball_radius_mm}) mm; is the "
                f"ball radius or pixmm wrong? (got {contact_mm[bad].round(3).tolist()} mm)"
            )

    def __len__(self) -> int:
        return len(self.images)

    @property
    def shape(self) -> tuple[int, int]:
        return self.background.shape[:2]

    def subset(self, index) -> BallPresses:
        index = np.asarray(index)
        return BallPresses(self.images[index], self.background, self.centers_px[index], self.radii_px[index],
                           self.ball_radius_mm, self.pixmm)

    def sphere_gradients(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The ball's exact slopes (gx, gy; mm/mm) inside press i's contact circle, that circle's mask, and
        the ball's height (mm, toward the camera, up to a constant)."""
        return sphere_cap(self.shape, self.centers_px[i], self.radii_px[i], self.ball_radius_mm, self.pixmm)


def sphere_cap(shape, center_px, contact_radius_px: float, ball_radius_mm: float, pixmm: float):
    """Slopes, contact mask and height of a ball pressed so that its contact circle is the one given."""
    h, w = shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    dx = (u - center_px[0]) * pixmm
    dy = (v - center_px[1]) * pixmm
    rho2 = dx * dx + dy * dy
    inside = rho2 < (contact_radius_px * pixmm) ** 2
    s = np.sqrt(np.clip(ball_radius_mm**2 - rho2, 1e-12, None))
    gx = np.where(inside, -dx / s, 0.0)  # the height sqrt(R² − ρ²) falls away from the centre
    gy = np.where(inside, -dy / s, 0.0)
    return gx, gy, inside, np.where(inside, s, np.nan)


def detect_contact_circle(image: np.ndarray, background: np.ndarray, max_radius_px: float = 200.0):
    """Centre (col, row) and radius (px) of a ball's contact circle, or None when nothing changed.

    The rim is where the slope, and so the colour change, is strongest: from a rough centre (the centroid
    of the strongest change), find the peak change along 90 rays, fit a circle to the peaks and trim
    outliers; repeat once from the fitted centre. On the 48 real presses this lands 2.8 px (median) from
    the annotated centre with a radius 3.5 px short, so annotated circles remain better where they exist.
    """
    diff = np.linalg.norm(image.astype(np.float32) - background.astype(np.float32), axis=-1)
    diff = cv2.GaussianBlur(diff, (0, 0), 2.0)
    if diff.max() < 10.0:
        return None
    labels, n = ndimage.label(diff > 0.5 * diff.max())
    biggest = 1 + int(np.argmax(ndimage.sum_labels(np.ones_like(diff), labels, np.arange(1, n + 1))))
    v, u = np.nonzero(labels == biggest)
    center, radius = np.array([u.mean(), v.mean()]), 0.0
    theta = np.linspace(0.0, 2 * np.pi, 90, endpoint=False)
    steps = np.arange(3.0, max_radius_px, 0.5)
    for _ in range(2):
        xs = center[0] + np.cos(theta)[:, None] * steps
        ys = center[1] + np.sin(theta)[:, None] * steps
        profile = ndimage.map_coordinates(diff, [ys, xs], order=1, mode="nearest")
        peak = steps[np.argmax(profile, axis=1)]
        px, py = center[0] + np.cos(theta) * peak, center[1] + np.sin(theta) * peak
        keep = np.ones(theta.size, bool)
        for _ in range(3):
            cx, cy, radius = _fit_circle(px[keep], py[keep])
            resid = np.abs(np.hypot(px - cx, py - cy) - radius)
            keep = resid < max(2.5 * np.median(resid), 1.0)
        center = np.array([cx, cy])
    return center, float(radius)


def _fit_circle(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Algebraic (Kåsa) least-squares circle through points."""
    A = np.column_stack([x, y, np.ones_like(x)])
    sol = np.linalg.lstsq(A, x * x + y * y, rcond=None)[0]
    cx, cy = sol[0] / 2, sol[1] / 2
    return float(cx), float(cy), float(np.sqrt(sol[2] + cx * cx + cy * cy))


def load_presses(path: str | Path, ball_radius_mm: float, pixmm: float, bgr: bool = True) -> BallPresses:
    """Read ball presses from a dataPack-style npz or from a folder with ``circles.csv`` (see module doc)."""
    path = Path(path)
    if path.is_dir():
        return _load_folder(path, ball_radius_mm, pixmm)
    if not path.is_file():
        raise InputError(f"presses: {path} is neither a file nor a folder")
    try:
        data = np.load(path, allow_pickle=False)
        images, f0 = data["imgs"], data["f0"]
        centers, radii = data["touch_center"], data["touch_radius"]
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"presses: {path} is not a dataPack-style npz (f0, imgs, touch_center, "
                         f"touch_radius): {exc}") from exc
    if bgr:
        images, f0 = images[..., ::-1], f0[..., ::-1]
    return BallPresses(np.ascontiguousarray(images, dtype=np.uint8), np.ascontiguousarray(f0, dtype=np.uint8),
                       np.asarray(centers, np.float64), np.asarray(radii, np.float64), float(ball_radius_mm),
                       float(pixmm))


def _read_rgb(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"presses: cannot read image {path}")
    return np.ascontiguousarray(img[..., ::-1])


def _load_folder(folder: Path, ball_radius_mm: float, pixmm: float) -> BallPresses:
    bg_files = [folder / f"background{s}" for s in IMAGE_SUFFIXES if (folder / f"background{s}").is_file()]
    if not bg_files:
        raise InputError(f"presses: {folder} has no background.png/.jpg no-contact frame")
    circles = folder / "circles.csv"
    if not circles.is_file():
        raise InputError(f"presses: {folder} has no circles.csv (image,col,row,radius_px)")
    background = _read_rgb(bg_files[0])
    images, centers, radii = [], [], []
    with circles.open(newline="") as f:
        for lineno, row in enumerate(csv.reader(f), start=1):
            if not row or row[0].strip().lower() in ("image", "name") or row[0].startswith("#"):
                continue
            if len(row) != 4:
                raise InputError(f"{circles}:{lineno}: expected image,col,row,radius_px, got {row}")
            img = _read_rgb(folder / row[0].strip())
            col, r0, rad = (float(x) for x in row[1:])
            if rad <= 0:
                found = detect_contact_circle(img, background)
                if found is None:
                    raise InputError(f"{circles}:{lineno}: no contact found in {row[0]}")
                (col, r0), rad = found
                log.info("detected contact circle in %s: (%.1f, %.1f) r=%.1f px", row[0], col, r0, rad)
            images.append(img)
            centers.append((col, r0))
            radii.append(rad)
    if not images:
        raise InputError(f"presses: {circles} lists no images")
    return BallPresses(np.stack(images), background, np.asarray(centers), np.asarray(radii), float(ball_radius_mm),
                       float(pixmm))
