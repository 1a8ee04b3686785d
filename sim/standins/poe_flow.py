"""Exact synthetic frames for the POE frontends: a textured table plane seen by a pinhole camera.

Each frame is the texture warped by the exact plane-to-image homography ``K [r1 r2 t]`` of the camera
pose, so the true flow, the true inter-frame rotation and the true point of expansion are known in closed
form. This is the POE frontends' test bed (and a stand-in world for the servo bench until the full
simulator is used). The texture is band-limited multi-octave noise; a mip level is picked per frame so
that a texel is never much smaller than an image pixel (no aliasing at 1 m, detail at 20 cm).
"""

from __future__ import annotations

import cv2
import numpy as np

from vtloc.frontends.core.poses import check_matrix4, inverse


def noise_texture(size_px: int = 4096, seed: int = 0, octaves: int = 7) -> np.ndarray:
    """A seeded, contrast-stretched multi-octave noise texture (size_px × size_px, uint8 gray)."""
    rng = np.random.default_rng(seed)
    acc = np.zeros((size_px, size_px), np.float32)
    for octave in range(octaves):
        cells = max(4, size_px >> (octaves - octave + 1))
        coarse = rng.standard_normal((cells, cells)).astype(np.float32)
        acc += cv2.resize(coarse, (size_px, size_px), interpolation=cv2.INTER_CUBIC) * (0.8**octave)
    acc -= acc.mean()
    acc /= 3.0 * acc.std()
    return np.clip(127.5 + 127.5 * acc, 0, 255).astype(np.uint8)


class PlanarScene:
    """A textured plane z = table_z_m in world, centred at ``centre_xy_m``, ``extent_m`` wide."""

    def __init__(self, texture: np.ndarray, extent_m: float = 3.0, centre_xy_m=(0.0, 0.0),
                 table_z_m: float = 0.0):
        tex = np.asarray(texture)
        if tex.ndim != 2 or tex.dtype != np.uint8 or tex.shape[0] != tex.shape[1]:
            raise ValueError(f"texture: expected a square uint8 gray image, got {tex.dtype} {tex.shape}")
        self.extent_m = float(extent_m)
        self.centre_xy_m = np.asarray(centre_xy_m, dtype=np.float64)
        self.table_z_m = float(table_z_m)
        self.texel_m = self.extent_m / tex.shape[0]
        self.levels = [tex]
        while self.levels[-1].shape[0] > 256:
            self.levels.append(cv2.pyrDown(self.levels[-1]))

    @classmethod
    def seeded(cls, seed: int = 0, size_px: int = 4096, extent_m: float = 3.0) -> PlanarScene:
        return cls(noise_texture(size_px, seed), extent_m)

    def plane_normal_world(self) -> np.ndarray:
        return np.array([0.0, 0.0, 1.0])

    def _texel_to_world_xy1(self, level: int) -> np.ndarray:
        """3×3 map from level-``level`` texel centres (integer coords) to homogeneous world (X, Y, 1)."""
        scale = self.texel_m * 2**level
        half = self.extent_m / 2
        # pyrDown texel i of level L covers level-0 texels [i·2^L, (i+1)·2^L): its centre is (i + 0.5)·2^L − 0.5.
        offset = 0.5 * self.texel_m * 2**level - half
        return np.array([
            [scale, 0.0, self.centre_xy_m[0] + offset],
            [0.0, scale, self.centre_xy_m[1] + offset],
            [0.0, 0.0, 1.0],
        ])

    def plane_homography(self, K: np.ndarray, world_T_cam: np.ndarray) -> np.ndarray:
        """3×3 map from homogeneous world plane points (X, Y, 1) to image pixels."""
        cam_T_world = inverse(check_matrix4(world_T_cam, "world_T_cam"))
        R, t = cam_T_world[:3, :3], cam_T_world[:3, 3]
        M = np.column_stack([R[:, 0], R[:, 1], R[:, 2] * self.table_z_m + t])
        return np.asarray(K, dtype=np.float64) @ M

    def render(self, K: np.ndarray, world_T_cam: np.ndarray, width: int, height: int) -> np.ndarray:
        """The RGB uint8 image of the plane; pixels that see no plane (above the horizon) are black."""
        K = np.asarray(K, dtype=np.float64)
        cam_T_world = inverse(check_matrix4(world_T_cam, "world_T_cam"))
        depth_m = abs(cam_T_world[2, :3] @ np.array([0, 0, self.table_z_m]) + cam_T_world[2, 3])
        footprint_m = depth_m / K[0, 0]
        level = int(np.clip(np.floor(np.log2(max(footprint_m / self.texel_m, 1.0))), 0, len(self.levels) - 1))
        H = self.plane_homography(K, world_T_cam) @ self._texel_to_world_xy1(level)
        gray = cv2.warpPerspective(self.levels[level], H, (int(width), int(height)), flags=cv2.INTER_LINEAR,
                                   borderMode=cv2.BORDER_REFLECT101)
        return np.repeat(gray[:, :, None], 3, axis=2)


def true_poe_px(K: np.ndarray, world_T_cam0: np.ndarray, world_T_cam1: np.ndarray) -> np.ndarray:
    """The exact POE of the pair: camera 0's motion direction projected through K (may be outside)."""
    c0, c1 = np.asarray(world_T_cam0), np.asarray(world_T_cam1)
    direction_cam0 = c0[:3, :3].T @ (c1[:3, 3] - c0[:3, 3])
    p = np.asarray(K) @ direction_cam0
    return p[:2] / p[2]


def relative_rotation(world_T_cam0: np.ndarray, world_T_cam1: np.ndarray) -> np.ndarray:
    """``cam1_R_cam0``: the rotation that maps camera-0 coordinates of a direction to camera 1."""
    return np.asarray(world_T_cam1)[:3, :3].T @ np.asarray(world_T_cam0)[:3, :3]
