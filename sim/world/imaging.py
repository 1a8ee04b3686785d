"""What a real camera and a real cell do to the rendered images: auto-exposure that drifts, specular
highlights on the object, the hand's shadow near the table, and stereo depth with its noise, scale bias
and holes.

``CellImaging`` post-processes one camera's render (before sensor noise) for the errors that the
scenario's ``cell.lighting`` and ``cell.depth`` blocks switch on; with both off it is not used at all,
so the perfect lab's images are unchanged.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from vtloc.frontends.core.poses import inverse
from vtloc.frontends.core.rig import CameraConfig
from vtloc.sim.world.cell import CellErrors

EXPOSURE_PERIOD_S = 2.5          # auto-exposure drifts over about this long
HIGHLIGHT_SPOTS = 8              # glossy spots on the object's surface
HIGHLIGHT_SHININESS = 150.0      # cosine lobe exponent: a highlight about 7° wide
HIGHLIGHT_RADIUS_M = 0.002       # a spot's size on the object
TO_LIGHT = np.array([0.0, 0.0, 1.0])   # the main light is overhead
HAND_RADIUS_M = 0.06             # the hand (gripper, sensors) as a disc, for its shadow
SHADOW_HEIGHT_M = 0.3            # the shadow shows below this height above the table
OBJECT_ABOVE_TABLE_M = 0.002     # a pixel this much closer than the table plane shows the object


class CellImaging:
    """Cell effects for one camera, drawn once per world (spots) and per frame (holes, noise)."""

    def __init__(self, errors: CellErrors, cam: CameraConfig, rays: np.ndarray | None, part_mesh,
                 world_T_obj: np.ndarray, table_z_m: float):
        self.errors = errors
        self.lighting = errors.config.lighting
        self.depth_cfg = errors.config.depth
        self.cam = cam
        self.table_z_m = float(table_z_m)
        if rays is None:   # pinhole: normalized coordinates of each pixel centre
            u, v = np.meshgrid(np.arange(cam.width, dtype=np.float64), np.arange(cam.height, dtype=np.float64))
            rays = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy], axis=-1)
        self.rays = np.concatenate([rays, np.ones((*rays.shape[:2], 1))], axis=-1)   # H×W×3, z = 1
        rng = np.random.default_rng(np.random.SeedSequence([errors.rng_seed, 0x5B07]))
        self.spots, self.spot_normals = self._spots(part_mesh, world_T_obj, rng)

    @staticmethod
    def _spots(mesh, world_T_obj: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray]:
        """Glossy spots on faces that look up (where an overhead light can glint), in the world."""
        normals = np.asarray(mesh.face_normals) @ world_T_obj[:3, :3].T
        up = np.flatnonzero(normals[:, 2] > 0.3)
        if up.size == 0:
            return np.zeros((0, 3)), np.zeros((0, 3))
        area = np.asarray(mesh.area_faces)[up]
        faces = rng.choice(up, size=HIGHLIGHT_SPOTS, p=area / area.sum())
        tri = np.asarray(mesh.triangles)[faces]
        w = rng.dirichlet(np.ones(3), size=len(faces))
        points = np.einsum("ij,ijk->ik", w, tri)
        world = points @ world_T_obj[:3, :3].T + world_T_obj[:3, 3]
        return world, normals[faces]

    # ----------------------------------------------------------------------------------------- colour
    def color(self, rgb: np.ndarray, depth_m: np.ndarray, world_T_cam: np.ndarray, world_T_hand: np.ndarray,
              t_s: float) -> np.ndarray:
        """The render as the camera records it: gain, highlights and shadow (float image, 0..255)."""
        light = self.lighting
        img = rgb.astype(np.float32)
        if light.shadow > 0 and world_T_hand is not None:
            img *= self._shadow(depth_m, world_T_cam, world_T_hand)[..., None]
        if light.specular > 0 and len(self.spots):
            img += self._highlights(world_T_cam)[..., None]
        if light.gain_variation > 0:
            img *= 1.0 + light.gain_variation * math.sin(2 * math.pi * t_s / EXPOSURE_PERIOD_S + self.errors.gain_phase)
        return img

    def _world_points(self, depth_m: np.ndarray, world_T_cam: np.ndarray) -> np.ndarray:
        p_cam = self.rays * depth_m[..., None]
        return p_cam @ world_T_cam[:3, :3].T + world_T_cam[:3, 3]

    def _shadow(self, depth_m: np.ndarray, world_T_cam: np.ndarray, world_T_hand: np.ndarray) -> np.ndarray:
        """A soft dark disc under the hand on whatever the camera sees there, darker as the hand comes down."""
        hand = world_T_hand[:3, 3]
        height = hand[2] - self.table_z_m
        if height >= SHADOW_HEIGHT_M:
            return np.ones(depth_m.shape, np.float32)
        pts = self._world_points(np.where(depth_m > 0, depth_m, 0.0), world_T_cam)
        r = np.hypot(pts[..., 0] - hand[0], pts[..., 1] - hand[1])
        inside = 1.0 / (1.0 + np.exp((r - HAND_RADIUS_M) / (0.2 * HAND_RADIUS_M)))   # soft edge
        strength = self.lighting.shadow * (1.0 - height / SHADOW_HEIGHT_M)
        return (1.0 - strength * inside * (depth_m > 0)).astype(np.float32)

    def _highlights(self, world_T_cam: np.ndarray) -> np.ndarray:
        """Bright blobs where the overhead light's reflection at a spot points at the camera."""
        out = np.zeros((self.cam.height, self.cam.width), np.float32)
        centre = world_T_cam[:3, 3]
        to_cam = centre - self.spots
        dist = np.linalg.norm(to_cam, axis=1)
        to_cam /= dist[:, None]
        reflect = 2 * (self.spot_normals @ TO_LIGHT)[:, None] * self.spot_normals - TO_LIGHT
        lobe = np.clip(np.einsum("ij,ij->i", reflect, to_cam), 0.0, 1.0) ** HIGHLIGHT_SHININESS
        p_cam = (inverse(world_T_cam) @ np.c_[self.spots, np.ones(len(self.spots))].T).T[:, :3]
        uv, _ = cv2.projectPoints(p_cam.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.cam.K,
                                  self.cam.dist_coeffs)
        uv = uv.reshape(-1, 2)
        for (u, v), z, peak in zip(uv, p_cam[:, 2], 255.0 * self.lighting.specular * lobe):
            if peak < 2.0 or z <= 0 or not (0 <= u < self.cam.width and 0 <= v < self.cam.height):
                continue
            sigma = max(1.0, self.cam.fx * HIGHLIGHT_RADIUS_M / z)
            r = int(3 * sigma) + 1
            u0, v0 = round(float(u)), round(float(v))
            ys, xs = np.mgrid[max(0, v0 - r):min(self.cam.height, v0 + r + 1),
                              max(0, u0 - r):min(self.cam.width, u0 + r + 1)]
            out[ys, xs] += peak * np.exp(-((xs - u) ** 2 + (ys - v) ** 2) / (2 * sigma**2))
        return out

    # ------------------------------------------------------------------------------------------ depth
    @property
    def changes_depth(self) -> bool:
        d = self.depth_cfg
        return d.stereo or d.scale_bias_rel > 0 or d.object_holes > 0

    def depth(self, depth_m: np.ndarray, world_T_cam: np.ndarray, rng: np.random.Generator,
              fallback_sigma_m: float) -> np.ndarray:
        """Depth as a stereo camera reports it: scaled, with z²-growing noise, and holes on the object."""
        d = depth_m.astype(np.float64) * self.errors.depth_scale
        cfg = self.depth_cfg
        if cfg.stereo:
            sigma = d * d * cfg.disparity_noise_px / (self.cam.fx * cfg.baseline_m)
        else:
            sigma = fallback_sigma_m
        d = d + sigma * rng.standard_normal(d.shape)
        if cfg.object_holes > 0:
            plane = self._table_depth(world_T_cam)
            on_object = (depth_m > 0) & (depth_m < plane - OBJECT_ABOVE_TABLE_M)
            # blobby holes (glints saturate patches, not single pixels): thresholded smooth noise
            coarse = rng.standard_normal((max(2, self.cam.height // 16), max(2, self.cam.width // 16)))
            smooth = cv2.resize(coarse.astype(np.float32), (self.cam.width, self.cam.height),
                                interpolation=cv2.INTER_CUBIC)
            cut = np.quantile(smooth[on_object], 1.0 - cfg.object_holes) if on_object.any() else np.inf
            d[on_object & (smooth >= cut)] = 0.0
        return np.where(depth_m > 0, d, 0.0)

    def _table_depth(self, world_T_cam: np.ndarray) -> np.ndarray:
        dz = self.rays @ world_T_cam[:3, :3][2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (self.table_z_m - world_T_cam[2, 3]) / dz
        return np.where(t > 0, t, np.inf)
