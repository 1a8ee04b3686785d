"""A small synthetic log with every record type, so ``vtloc inspect --example`` has something real to
show before the simulator exists. The pictures are simple drawings (a textured table and a white box
that grows as the hand descends), not renders; the sim world (``vtloc.sim``) makes the real ones."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from vtloc.frontends.core import poses
from vtloc.frontends.core.records import CameraFrame, GelSightFrame, GelSightTruth, GroundTruth, RobotState
from vtloc.frontends.core.rig import RigConfig, load_rig
from vtloc.fusion.log.writer import LogWriter, object_metadata

_BOX_HALF_M = np.array([0.02, 0.015, 0.01])
_BOX_VERTICES = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (0, 2)], float) * _BOX_HALF_M
_BOX_FACES = np.array([[0, 2, 3], [0, 3, 1], [4, 5, 7], [4, 7, 6], [0, 1, 5], [0, 5, 4],
                       [2, 6, 7], [2, 7, 3], [0, 4, 6], [0, 6, 2], [1, 3, 7], [1, 7, 5]])


def _table_image(h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    """Dark table with a low-contrast blotchy texture, smooth enough to compress well."""
    noise = rng.random((h // 16 + 1, w // 16 + 1)).astype(np.float32)
    blotch = cv2.resize(noise, (w, h), interpolation=cv2.INTER_CUBIC)
    gray = np.clip(20 + 30 * blotch, 0, 255).astype(np.uint8)
    return np.repeat(gray[:, :, None], 3, axis=2)


def _camera_frame(cam, stamp_ns: int, height_m: float, table: np.ndarray, rng) -> CameraFrame:
    rgb = table.copy()
    half_w = max(2, int(cam.fx * _BOX_HALF_M[0] / height_m))
    half_h = max(2, int(cam.fy * _BOX_HALF_M[1] / height_m))
    u0 = int(cam.cx - cam.fx * cam.hand_T_cam.translation_m[0] / height_m)
    v0 = int(cam.cy)
    cv2.rectangle(rgb, (u0 - half_w, v0 - half_h), (u0 + half_w, v0 + half_h), (235, 235, 235), -1)
    rgb = np.clip(rgb.astype(np.int16) + rng.integers(-3, 4, rgb.shape), 0, 255).astype(np.uint8)
    depth = None
    if cam.has_depth:
        depth = np.full(rgb.shape[:2], round(height_m * 1000), dtype=np.uint16)
        if height_m < cam.depth_min_range_m:
            depth[:] = 0          # the RGB-D camera sees nothing this close
    return CameraFrame(stamp_ns, cam.name, rgb, depth)


def _gelsight(rig: RigConfig, stamp_ns: int, press_mm: float) -> tuple[GelSightFrame, GelSightTruth]:
    gs = rig.gelsight
    h, w = gs.height, gs.width
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) * gs.pixmm ** 2
    ball_mm = 2.0
    depth = np.clip(press_mm - r2 / (2 * ball_mm), 0, None).astype(np.float32)
    mask = depth > 0
    gy, gx = np.gradient(depth, gs.pixmm)
    normals = np.dstack([-gx, -gy, np.ones_like(depth)]).astype(np.float32)
    normals /= np.linalg.norm(normals, axis=2, keepdims=True)
    image = np.empty((h, w, 3), np.uint8)
    image[:] = (120, 110, 130)
    shade = (60 * normals[:, :, :2]).astype(np.int16)
    image[:, :, 0] = np.clip(image[:, :, 0] + shade[:, :, 0], 0, 255)
    image[:, :, 2] = np.clip(image[:, :, 2] + shade[:, :, 1], 0, 255)
    return GelSightFrame(stamp_ns, image), GelSightTruth(stamp_ns, depth, normals, mask)


def write_example_log(path: str | Path, frames: int = 6, seed: int = 0, rig: RigConfig | None = None,
                      overwrite: bool = True) -> Path:
    """Write ``frames`` steps of a descent onto a box: robot states, camera frames (JPEG color, depth),
    GelSight frames, ground truth, and estimates with POE overlays and the mesh. Returns the path.
    ``overwrite=False`` refuses an existing file."""
    if frames < 2:
        raise ValueError(f"frames: need at least 2, got {frames}")
    rig = rig or load_rig()
    rng = np.random.default_rng(seed)
    path = Path(path)
    world_T_obj = poses.make_pose(poses.rotvec_to_matrix([0, 0, 0.1]), [0.4, 0.1, 0.0])
    heights = np.linspace(0.5, 0.0, frames)
    tables = {cam.name: _table_image(cam.height, cam.width, rng) for cam in rig.cameras}
    approach = poses.make_pose(np.diag([1.0, -1.0, -1.0]))          # hand z points down at the table
    with LogWriter(path, rig=rig, metadata={"object": object_metadata("example_box"),
                                            "example": {"frames": frames, "seed": seed}},
                   overwrite=overwrite) as log:
        for k, height in enumerate(heights):
            stamp = 1_000_000_000 + k * 33_333_333
            top = world_T_obj[:3, 3] + np.array([0.0, 0.0, 2 * _BOX_HALF_M[2]])
            world_T_hand = poses.make_pose(approach[:3, :3], top + np.array([0.0, 0.0, height]))
            play = poses.make_pose(poses.rotvec_to_matrix(rng.normal(0, 0.003, 3)))
            log.write(RobotState(stamp, world_T_hand, np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.1 * k])))
            log.write(GroundTruth(stamp, world_T_obj, world_T_hand @ play, in_contact=bool(height <= 0)))
            for cam in rig.cameras:
                log.write(_camera_frame(cam, stamp, max(height, 0.02) + 0.04, tables[cam.name], rng))
            gel, truth = _gelsight(rig, stamp, press_mm=1.0 if height <= 0 else 0.0)
            log.write(gel)
            log.write(truth)
            err = poses.make_pose(poses.rotvec_to_matrix(rng.normal(0, 0.01, 3)), rng.normal(0, 0.005, 3))
            sigma = np.array([0.02, 0.02, 0.02, 0.005, 0.005, 0.01]) * (1 + height)
            log.write_estimate(stamp, world_T_obj @ err, np.diag(sigma ** 2),
                               {"keyframes": k + 1, "tactile_factors": int(height <= 0), "gating": []})
            for cam in rig.cameras:
                log.write_poe(stamp, cam.name, [cam.cx + rng.normal(0, 5), cam.cy + rng.normal(0, 5)],
                              [cam.cx, cam.cy])
            log.write_mesh(stamp, _BOX_VERTICES, _BOX_FACES, world_T_obj @ err)
    return path
