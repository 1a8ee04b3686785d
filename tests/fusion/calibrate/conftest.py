"""Fixtures of the calibration tests.

``synthetic_session`` builds a ``BoardSession`` from geometry alone, with no rendering: the board's
corners projected by each camera's true mount and intrinsics from the true hand (forward kinematics plus
a per-hold offset and per-frame wrist play), with pixel noise, at frames stamped late by a latency; the
rig passed to the calibration keeps the nominal numbers. It runs in a second, so the hand-eye logic
(accuracy, σ, the refusals) is tested on many seeds. ``sim_calibration_log`` is one short rendered
``handeye`` session with small cameras (about a minute and a half), shared by the end-to-end tests.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vtloc.factors.board import project
from vtloc.frontends.core import typed_config
from vtloc.frontends.core.calibration_poses import ViewPlan, plan_board_views
from vtloc.frontends.core.charuco import BoardSpec
from vtloc.frontends.core.poses import inverse, make_pose
from vtloc.frontends.core.rig import RigConfig, load_rig
from vtloc.fusion.calibrate.board import Detection
from vtloc.fusion.calibrate.session import BoardSession

BOARD = "charuco:9x7,30,22,DICT_4X4_50"


def _perturb(T, mm, deg, rng):
    d = rng.normal(size=3)
    w = rng.normal(size=3)
    return T @ make_pose(Rotation.from_rotvec(np.radians(deg) * w / np.linalg.norm(w)).as_matrix(),
                         1e-3 * mm * d / np.linalg.norm(d))


@dataclass
class Synthetic:
    session: BoardSession
    rig: RigConfig                      # the nominal rig the calibration is given
    spec: BoardSpec
    true_hand_T_cam: dict[str, np.ndarray]
    true_K: dict[str, np.ndarray]
    world_T_board: np.ndarray


def make_synthetic(seed: int = 0, views: int = 14, frames: int = 10, play_deg: float = 0.2, hold_mm: float = 0.15,
                   pixel_sigma: float = 0.1, latency_ms: float = 40.0, plan: ViewPlan | None = None,
                   off_hold: int | None = None) -> Synthetic:
    """A still-hold board session; ``off_hold`` puts that hold's hand 0.5° and 1 mm off its kinematics."""
    rng = np.random.default_rng(seed)
    rig = load_rig()
    spec = BoardSpec.parse(BOARD)
    R_b = np.diag([1.0, -1.0, -1.0])
    world_T_board = make_pose(R_b, np.array([0.5, 0.0, 0.003]) - R_b @ spec.center_m)
    plan = plan or ViewPlan(count=views)
    poses = plan_board_views(world_T_board, spec.size_m, spec.corners_m(), rig, plan, seed=seed)
    true_X = {c.name: _perturb(c.hand_T_cam.matrix(), 1.5, 0.45, rng) for c in rig.cameras}
    true_K = {c.name: np.array([c.fx * 1.003, c.fy * 1.003, c.cx + 1.5, c.cy - 1.0]) for c in rig.cameras}
    wrist = make_pose(t=[0.0, 0.0, -0.17])
    stamps, fk, dets = [], [], {c.name: [] for c in rig.cameras}
    t = 1_000_000_000
    corners = spec.corners_m()
    for h, T in enumerate(poses):
        if h > 0:   # a move from the last pose: states along a straight blend
            prev = fk[-1]
            for s in np.linspace(0, 1, 40)[1:-1]:
                t += 10_000_000
                stamps.append(t)
                M = prev.copy()
                M[:3, 3] = (1 - s) * prev[:3, 3] + s * T[:3, 3]
                M[:3, :3] = Rotation.from_matrix([prev[:3, :3], T[:3, :3]]).mean(weights=[1 - s, s]).as_matrix()
                fk.append(M)
        offset = _perturb(np.eye(4), hold_mm, 0.0, rng) if off_hold != h else _perturb(np.eye(4), 1.0, 0.5, rng)
        hold_start = t + 10_000_000
        for _ in range(100):   # a one-second hold at 100 Hz
            t += 10_000_000
            stamps.append(t)
            fk.append(T)
        for f in range(frames):
            exposure = hold_start + int((0.3 + 0.6 * f / frames) * 1e9)
            play = make_pose(Rotation.from_rotvec(np.radians(play_deg) * rng.normal(size=3)).as_matrix())
            true_hand = T @ offset @ wrist @ play @ inverse(wrist)
            for cam in rig.cameras:
                C = true_hand @ true_X[cam.name]
                p = (inverse(C) @ world_T_board @ np.c_[corners, np.ones(len(corners))].T).T[:, :3]
                px = project(p, true_K[cam.name], cam.dist_coeffs) + pixel_sigma * rng.normal(size=(len(p), 2))
                inside = (p[:, 2] > 0) & np.all((px > 5) & (px < [cam.width - 5, cam.height - 5]), axis=1)
                if inside.sum() >= 6:
                    dets[cam.name].append(Detection(exposure + int(latency_ms * 1e6), cam.name,
                                                    np.flatnonzero(inside), px[inside]))
    session = BoardSession("synthetic", None, {}, np.asarray(stamps, dtype=np.int64), np.asarray(fk), dets,
                           {c: len(d) for c, d in dets.items()})
    return Synthetic(session, rig, spec, true_X, true_K, world_T_board)


@pytest.fixture(scope="module")
def synthetic():
    """``synthetic(seed=..., views=..., ...)``: a cached synthetic session."""
    cache = {}

    def get(**kwargs):
        key = json.dumps(kwargs, sort_keys=True, default=str)
        if key not in cache:
            cache[key] = make_synthetic(**kwargs)
        return cache[key]

    return get


def small_rig_yaml(path) -> str:
    """The default rig with half-size cameras (320x240), written to ``path``: a quick session to render."""
    import yaml

    data = typed_config.to_dict(load_rig())
    for cam in data["cameras"]:
        cam.update(width=320, height=240, cx=159.5, cy=119.5, fx=cam["fx"] / 2, fy=cam["fy"] / 2)
    typed_config.from_dict(RigConfig, data)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


SHORT_SESSION = {"calibration__views__count": 8, "calibration__views__hold_s": 0.6,
                 "calibration__views__distance_m": (0.2, 0.24), "calibration__touches__count": 3,
                 "calibration__touches__hold_s": 0.5}


@pytest.fixture(scope="session")
def sim_calibration_log(tmp_path_factory):
    """One short rendered ``handeye`` session (8 views, 3 touches, 320x240 cameras), seed 0."""
    from vtloc.fusion.session.sim import record_sim_run

    folder = tmp_path_factory.mktemp("calibration")
    rig_path = small_rig_yaml(folder / "small_rig.yaml")
    path = folder / "handeye.mcap"
    summary = record_sim_run(path, scenario="handeye", seed=0, rig=rig_path, scenario_overrides=dict(SHORT_SESSION))
    return summary
