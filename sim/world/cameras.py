"""Camera image synthesis for the synthetic world.

Each rig camera renders a pinhole image of the scene and then gets what a real camera adds:
- lens distortion (the wide camera): the pinhole image is rendered wider and supersampled, pre-filtered
  to about one output pixel, and resampled with ``cv2.remap`` through the camera's OpenCV distortion
  model, so the output obeys ``cv2.projectPoints(K, dist)``;
- defocus blur closer than ``color_min_range_m``, growing like a thin lens's blur circle (∝ 1/d);
- Gaussian sensor noise, then rounding to uint8;
- for RGB-D cameras, depth noise, quantization to mm and invalid (0) pixels closer than
  ``depth_min_range_m`` or beyond ``depth_max_range_m``.

Noise is drawn from a generator seeded by (run seed, camera index, stamp), so a frame does not depend on
which frames were rendered before it.
"""

from __future__ import annotations

import functools
import logging
import math

import cv2
import numpy as np
import trimesh

from vtloc.frontends.core.records import CameraFrame
from vtloc.frontends.core.rig import CameraConfig
from vtloc.sim.world.scenario import CameraNoiseConfig, TableConfig
from vtloc.sim.world.scene import CameraView

log = logging.getLogger(__name__)

BLUR_SIGMA_AT_HALF_RANGE_PX = 3.0   # defocus sigma when the scene is at half the usable colour range
SUPERSAMPLE = 2                     # distorted cameras render their pinhole image at this scale …
SUPERSAMPLE_SIGMA = 0.5             # … and pre-filter it with this sigma (output px) before the remap


def distort_normalized(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """OpenCV's radial-tangential (optionally rational) distortion of normalized coordinates (…×2)."""
    k = np.zeros(8)
    k[: len(dist)] = dist
    k1, k2, p1, p2, k3, k4, k5, k6 = k
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], axis=-1)


@functools.lru_cache(maxsize=8)
def undistorted_rays(cam: CameraConfig, iterations: int = 10) -> np.ndarray:
    """Normalized pinhole coordinates (H×W×2) seen by each pixel centre of the distorted image.

    OpenCV's iterative inverse stalls near the corners of strong barrel distortion (0.18 px off for the
    default wide camera), so its answer is polished with Newton's method on OpenCV's forward model.
    """
    u, v = np.meshgrid(np.arange(cam.width, dtype=np.float64), np.arange(cam.height, dtype=np.float64))
    target = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy], axis=-1)
    dist = cam.dist_coeffs
    pix = np.stack([u, v], axis=-1).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-9)
    xy = cv2.undistortPoints(pix, cam.K, dist, None, None, None, criteria).reshape(target.shape)
    h = 1e-7
    for _ in range(iterations):
        f = distort_normalized(xy, dist) - target
        bad = np.abs(f).max(axis=-1) * max(cam.fx, cam.fy) > 1e-6   # polish only where it is needed
        if not bad.any():
            break
        p, fb = xy[bad], f[bad]
        ex, ey = np.array([h, 0.0]), np.array([0.0, h])
        jx = (distort_normalized(p + ex, dist) - distort_normalized(p - ex, dist)) / (2 * h)
        jy = (distort_normalized(p + ey, dist) - distort_normalized(p - ey, dist)) / (2 * h)
        det = jx[:, 0] * jy[:, 1] - jy[:, 0] * jx[:, 1]
        p[:, 0] -= (jy[:, 1] * fb[:, 0] - jy[:, 0] * fb[:, 1]) / det
        p[:, 1] -= (-jx[:, 1] * fb[:, 0] + jx[:, 0] * fb[:, 1]) / det
        xy[bad] = p
    err_px = float(np.abs((distort_normalized(xy, dist) - target) * [cam.fx, cam.fy]).max())
    if err_px > 1e-3:
        log.warning("camera %s: distortion inverse is off by up to %.3g px", cam.name, err_px)
    xy.setflags(write=False)   # cached and shared
    return xy


class CameraSynth:
    """Renders ``CameraFrame`` records for one rig camera in one scene."""

    def __init__(self, cam: CameraConfig, index: int, noise: CameraNoiseConfig, seed: int,
                 visual_mesh: trimesh.Trimesh, world_T_obj: np.ndarray, table: TableConfig,
                 texture: np.ndarray, clutter=(), cell_errors=None, planes=()):
        """``cam`` is the true camera (a real cell's differs from the rig's); ``clutter`` other meshes on
        the table as (mesh, world_T_mesh); ``cell_errors`` the cell's lighting and depth effects, if any;
        ``planes`` printed sheets (``scene.TexturedPlane``, a calibration board)."""
        self.cam = cam
        self.index = index
        self.noise = noise
        self.seed = seed
        self.distorted = bool(np.any(cam.dist_coeffs != 0))
        if self.distorted:
            rays = undistorted_rays(cam)
            # A pinhole render at SUPERSAMPLE times the focal length, just large enough to cover every
            # ray: resampling a point-sampled (aliased) image would move edges by up to half a source pixel.
            ss = SUPERSAMPLE
            du, dv = ss * cam.fx * rays[..., 0], ss * cam.fy * rays[..., 1]
            cx_r, cy_r = math.ceil(-du.min()) + 2 * ss, math.ceil(-dv.min()) + 2 * ss
            w_r, h_r = cx_r + math.ceil(du.max()) + 3 * ss, cy_r + math.ceil(dv.max()) + 3 * ss
            self.render_K = np.array([[ss * cam.fx, 0.0, cx_r], [0.0, ss * cam.fy, cy_r], [0.0, 0.0, 1.0]])
            self.render_size = (w_r, h_r)
            self._map_x = (du + cx_r).astype(np.float32)
            self._map_y = (dv + cy_r).astype(np.float32)
        else:
            self.render_K = cam.K
            self.render_size = (cam.width, cam.height)
        self.view = CameraView(cam.name, visual_mesh, world_T_obj, table, texture, self.render_K, *self.render_size,
                               clutter=clutter, planes=planes)
        self.imaging = None
        if cell_errors is not None:
            cfg = cell_errors.config
            if cfg.lighting != type(cfg.lighting)() or cfg.depth != type(cfg.depth)():
                from vtloc.sim.world.imaging import CellImaging

                self.imaging = CellImaging(cell_errors, cam, undistorted_rays(cam) if self.distorted else None,
                                           visual_mesh, world_T_obj, table.z_m)

    def _rng(self, stamp_ns: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, self.index, int(stamp_ns)])

    def blur_sigma_px(self, depth_m: np.ndarray) -> float:
        """Defocus sigma for a frame whose central scene lies at the median of ``depth_m``."""
        if not self.noise.defocus_blur or self.noise.max_blur_sigma_px <= 0:
            return 0.0
        h, w = depth_m.shape
        centre = depth_m[h // 4: 3 * h // 4, w // 4: 3 * w // 4]
        valid = centre[centre > 0]
        if valid.size == 0:
            return 0.0
        d = float(np.median(valid))
        near = self.cam.color_min_range_m
        if d >= near:
            return 0.0
        return min(self.noise.max_blur_sigma_px, BLUR_SIGMA_AT_HALF_RANGE_PX * (near / d - 1.0))

    def render(self, world_T_cam: np.ndarray, stamp_ns: int, world_T_hand: np.ndarray | None = None,
               out_stamp_ns: int | None = None) -> CameraFrame:
        """A frame exposed at ``stamp_ns`` from ``world_T_cam``; stamped ``out_stamp_ns`` (the arrival, in a
        real cell) when given."""
        rgb, depth = self.view.render(world_T_cam)
        if self.distorted:
            # Pre-filter the supersampled render to about one output pixel, then resample through the lens.
            rgb = cv2.GaussianBlur(rgb, (0, 0), SUPERSAMPLE_SIGMA * SUPERSAMPLE)
            rgb = cv2.remap(rgb, self._map_x, self._map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            depth = cv2.remap(depth, self._map_x, self._map_y, cv2.INTER_NEAREST)
        rng = self._rng(stamp_ns)
        if self.imaging is not None:
            rgb = np.clip(self.imaging.color(rgb, depth, world_T_cam, world_T_hand, stamp_ns / 1e9), 0, 255)
            rgb = rgb.round().astype(np.uint8)
        sigma = self.blur_sigma_px(depth)
        if sigma > 0.3:
            rgb = cv2.GaussianBlur(rgb, (0, 0), sigma)
        if self.noise.rgb_noise_dn > 0:
            noisy = rgb.astype(np.float32) + self.noise.rgb_noise_dn * rng.standard_normal(
                rgb.shape, dtype=np.float32)
            rgb = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
        depth_mm = self._depth_mm(depth, rng, world_T_cam) if self.cam.has_depth else None
        return CameraFrame(stamp_ns=stamp_ns if out_stamp_ns is None else int(out_stamp_ns), camera_id=self.cam.name,
                           rgb=rgb, depth_mm=depth_mm)

    def _depth_mm(self, depth_m: np.ndarray, rng: np.random.Generator, world_T_cam: np.ndarray) -> np.ndarray:
        d = depth_m.astype(np.float64)
        sigma = self.cam.depth_noise_m * self.noise.depth_noise_scale
        if self.imaging is not None and self.imaging.changes_depth:
            d = self.imaging.depth(depth_m, world_T_cam, rng, sigma)
        elif sigma > 0:
            d = d + sigma * rng.standard_normal(d.shape)
        invalid = (depth_m <= 0) | (d < self.cam.depth_min_range_m) | (d > self.cam.depth_max_range_m)
        step = self.noise.depth_quantization_mm
        mm = np.rint(d * 1000.0 / step) * step
        mm[invalid] = 0
        return np.clip(mm, 0, np.iinfo(np.uint16).max).astype(np.uint16)

    def close(self) -> None:
        self.view.close()
