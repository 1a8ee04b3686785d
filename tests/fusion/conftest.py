"""Shared fixtures of the fusion tests: a small rig and a kit for writing and comparing logs."""

from __future__ import annotations

import numpy as np
import pytest

from vtloc.frontends.core import typed_config
from vtloc.frontends.core.records import CameraFrame, GelSightFrame, GelSightTruth, GroundTruth, RobotState
from vtloc.frontends.core.rig import RigConfig, load_rig
from vtloc.fusion.log.writer import LogWriter


def tiny_rig() -> RigConfig:
    """The default rig with 32x24 images, so logs stay small."""
    data = typed_config.to_dict(load_rig())
    for cam in data["cameras"]:
        cam.update(width=32, height=24, cx=15.5, cy=11.5, fx=cam["fx"] / 20, fy=cam["fy"] / 20)
    data["gelsight"].update(width=20, height=16)
    return typed_config.from_dict(RigConfig, data)


def random_pose(rng) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(0, 1.0, 3)).as_matrix()
    T[:3, 3] = rng.normal(0, 0.5, 3)
    return T


def smooth_rgb(rng, h, w) -> np.ndarray:
    """A smooth image (JPEG-friendly) plus mild noise."""
    yy, xx = np.mgrid[0:h, 0:w]
    base = np.stack([xx * 255 / w, yy * 255 / h, (xx + yy) * 127 / (w + h)], axis=2)
    return np.clip(base + rng.normal(0, 2, base.shape), 0, 255).astype(np.uint8)


def make_records(rig: RigConfig, frames: int, seed: int = 0) -> list:
    """Every record type at each of ``frames`` stamps, written in stamp order."""
    rng = np.random.default_rng(seed)
    out = []
    gs = rig.gelsight
    for k in range(frames):
        stamp = 1_700_000_000_000_000_000 + k * 33_333_333 + int(rng.integers(0, 1000))
        out.append(RobotState(stamp, random_pose(rng), rng.normal(0, 2, 6)))
        for cam in rig.cameras:
            depth = rng.integers(0, 65535, (cam.height, cam.width), dtype=np.uint16) if cam.has_depth else None
            out.append(CameraFrame(stamp, cam.name, smooth_rgb(rng, cam.height, cam.width), depth))
        out.append(GelSightFrame(stamp, rng.integers(0, 256, (gs.height, gs.width, 3), dtype=np.uint8)))
        out.append(GroundTruth(stamp, random_pose(rng), random_pose(rng), bool(k % 2)))
        normals = rng.normal(size=(gs.height, gs.width, 3)).astype(np.float32)
        out.append(GelSightTruth(stamp, rng.random((gs.height, gs.width), dtype=np.float32), normals,
                                 rng.random((gs.height, gs.width)) > 0.5))
    return out


def key(rec) -> tuple:
    return type(rec).__name__, rec.stamp_ns, getattr(rec, "camera_id", getattr(rec, "sensor_id", ""))


def assert_same(a, b, jpeg_tol: float | None = None) -> None:
    """Records equal bit for bit; camera color within ``jpeg_tol`` (mean abs) when it was JPEG."""
    assert type(a) is type(b) and a.stamp_ns == b.stamp_ns
    if isinstance(a, CameraFrame):
        assert a.camera_id == b.camera_id and a.rgb.shape == b.rgb.shape and b.rgb.dtype == np.uint8
        if jpeg_tol is None:
            assert np.array_equal(a.rgb, b.rgb)
        else:
            assert np.abs(a.rgb.astype(float) - b.rgb).mean() < jpeg_tol
        assert (a.depth_mm is None) == (b.depth_mm is None)
        if a.depth_mm is not None:
            assert b.depth_mm.dtype == np.uint16 and np.array_equal(a.depth_mm, b.depth_mm)
    elif isinstance(a, GelSightFrame):
        assert a.sensor_id == b.sensor_id and np.array_equal(a.image, b.image)
    elif isinstance(a, RobotState):
        assert np.array_equal(a.world_T_hand, b.world_T_hand) and np.array_equal(a.joints_rad, b.joints_rad)
    elif isinstance(a, GroundTruth):
        assert np.array_equal(a.world_T_obj, b.world_T_obj) and np.array_equal(a.world_T_hand, b.world_T_hand)
        assert a.in_contact == b.in_contact
    elif isinstance(a, GelSightTruth):
        assert b.depth_mm.dtype == np.float32 and np.array_equal(a.depth_mm, b.depth_mm)
        assert np.array_equal(a.normals, b.normals) and np.array_equal(np.asarray(a.mask), b.mask)
    else:
        raise AssertionError(f"unexpected record {type(a)}")


def write_log(path, records, rig=None, **kw):
    with LogWriter(path, rig=rig, **kw) as log:
        for rec in records:
            log.write(rec)
    return path


class LogKit:
    """The log helpers as one fixture: records of every type, writing them, comparing them."""

    tiny_rig = staticmethod(tiny_rig)
    random_pose = staticmethod(random_pose)
    smooth_rgb = staticmethod(smooth_rgb)
    make_records = staticmethod(make_records)
    key = staticmethod(key)
    assert_same = staticmethod(assert_same)
    write_log = staticmethod(write_log)


@pytest.fixture(scope="session")
def log_kit() -> type[LogKit]:
    return LogKit
