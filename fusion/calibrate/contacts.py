"""Contact circles in a GelSight image: where spherical features (a ball, a calibration block's domes)
press the gel, and how far.

A sphere pressed into the gel leaves a circle whose centre is the sphere centre's place on the gel (by
symmetry, whatever the tilt) and whose radius a gives the press depth, R − √(R² − a²). The rim is where
the slope, and so the colour change, is strongest: each blob of changed colour gets rays from its
centroid, the change's peak along each ray (sub-pixel, by a parabola through the top three samples), and
a circle fitted to the peaks with outliers trimmed; then once more from the fitted centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

RAYS = 120
MIN_RADIUS_PX = 8.0
CONTACT_DN = 12.0                           # a GelSight pixel is in contact where its colour moved this much
CONTACT_AREA_PX = 200                       # and a frame is in contact where this many are


def contact_area_px(image: np.ndarray, background: np.ndarray) -> int:
    """Pixels in contact: where the colour (smoothed over 5 px, against the sensor's noise) moved by more
    than ``CONTACT_DN``."""
    diff = ndimage.uniform_filter(image.astype(np.float32) - background.astype(np.float32), size=(5, 5, 1))
    return int((np.linalg.norm(diff, axis=-1) > CONTACT_DN).sum())


@dataclass
class ContactCircle:
    """A contact circle: centre (col, row) and radius in pixels, and its fit's RMS residual (px)."""

    center_px: np.ndarray
    radius_px: float
    fit_rms_px: float
    rays: int


def color_change(image: np.ndarray, background: np.ndarray, blur_px: float = 1.5) -> np.ndarray:
    """How far each pixel's colour moved (smoothed before the norm, so that noise does not add up)."""
    diff = cv2.GaussianBlur(image.astype(np.float32) - background.astype(np.float32), (0, 0), blur_px)
    return np.linalg.norm(diff, axis=-1)


def _fit_circle(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    A = np.column_stack([x, y, np.ones_like(x)])
    sol = np.linalg.lstsq(A, x * x + y * y, rcond=None)[0]
    cx, cy = sol[0] / 2, sol[1] / 2
    return float(cx), float(cy), float(np.sqrt(max(sol[2] + cx * cx + cy * cy, 0.0)))


def _rim(diff: np.ndarray, center: np.ndarray, reach_px: float) -> tuple[np.ndarray, np.ndarray]:
    """The change's peak along rays from ``center`` out to ``reach_px`` (sub-pixel)."""
    theta = np.linspace(0.0, 2 * np.pi, RAYS, endpoint=False)
    steps = np.arange(2.0, reach_px, 0.5)
    xs = center[0] + np.cos(theta)[:, None] * steps
    ys = center[1] + np.sin(theta)[:, None] * steps
    profile = ndimage.map_coordinates(diff, [ys, xs], order=1, mode="nearest")
    i = np.clip(np.argmax(profile, axis=1), 1, len(steps) - 2)
    rows = np.arange(RAYS)
    a, b, c = profile[rows, i - 1], profile[rows, i], profile[rows, i + 1]
    den = a - 2 * b + c
    shift = np.where(den < 0, 0.5 * (a - c) / np.where(den < 0, den, -1.0), 0.0)
    peak = steps[i] + 0.5 * np.clip(shift, -1.0, 1.0)
    return center[0] + np.cos(theta) * peak, center[1] + np.sin(theta) * peak


def find_contact_circles(image: np.ndarray, background: np.ndarray, threshold_dn: float = 12.0,
                         max_circles: int = 8) -> list[ContactCircle]:
    """The contact circles of an image against its no-contact background, largest first."""
    diff = color_change(image, background)
    if diff.max() < threshold_dn:
        return []
    labels, n = ndimage.label(diff > max(threshold_dn, 0.2 * float(diff.max())))
    if n == 0:
        return []
    sizes = ndimage.sum_labels(np.ones_like(diff), labels, np.arange(1, n + 1))
    out = []
    for lab in np.argsort(sizes)[::-1][:max_circles] + 1:
        v, u = np.nonzero(labels == lab)
        if len(u) < np.pi * MIN_RADIUS_PX**2:
            continue
        center = np.array([u.mean(), v.mean()])
        reach = 1.6 * np.sqrt(len(u) / np.pi) + 6.0
        for _ in range(2):
            px, py = _rim(diff, center, reach)
            keep = np.ones(RAYS, bool)
            for _ in range(3):
                cx, cy, r = _fit_circle(px[keep], py[keep])
                resid = np.abs(np.hypot(px - cx, py - cy) - r)
                keep = resid < max(3.0 * 1.4826 * np.median(resid), 0.5)
            center = np.array([cx, cy])
        rms = float(np.sqrt(np.mean(resid[keep] ** 2)))
        if r >= MIN_RADIUS_PX:
            out.append(ContactCircle(center, r, rms, int(keep.sum())))
    return out
