"""`vtloc sim` logs: complete (cameras, robot, GelSight at contact, ground truth) and deterministic per seed.

A short approach on a small-image test rig keeps this fast; the GelSight keeps its real size.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import yaml
from mcap.records import DataEnd, Metadata
from mcap.stream_reader import StreamReader

from vtloc.frontends.core.errors import ConfigError
from vtloc.frontends.core.records import CameraFrame, GelSightFrame, GelSightTruth, GroundTruth, RobotState
from vtloc.frontends.core.rig import load_rig
from vtloc.frontends.core.typed_config import to_dict
from vtloc.fusion.log.reader import LogReader
from vtloc.fusion.session.sim import record_sim_run

SHORT = {"start_height_m": 0.12, "hand_speed_mps": 0.5, "touch__speed_mps": 0.02, "touch__hold_s": 0.04,
         "table__texture_px": 256}


def small_rig_path(tmp_path, scale: float = 0.25) -> str:
    """The default rig with every camera image scaled down (intrinsics scaled with pixel centres kept)."""
    rig = load_rig()
    cams = []
    for c in rig.cameras:
        cams.append(dataclasses.replace(
            c, width=round(c.width * scale), height=round(c.height * scale), fx=c.fx * scale, fy=c.fy * scale,
            cx=(c.cx + 0.5) * scale - 0.5, cy=(c.cy + 0.5) * scale - 0.5))
    path = tmp_path / "small_rig.yaml"
    path.write_text(yaml.safe_dump(to_dict(dataclasses.replace(rig, name="small", cameras=cams))))
    return str(path)


def run(tmp_path, name: str, seed: int = 4) -> tuple[str, object]:
    out = tmp_path / f"{name}.mcap"
    summary = record_sim_run(out, object_name="box_cutter", scenario="paper", seed=seed,
                             rig=small_rig_path(tmp_path), scenario_overrides=SHORT)
    return str(out), summary


def mcap_records(path: str) -> list:
    """Every MCAP record, with the wall-clock parts (the creation time, and the data CRC that covers it) blanked."""
    out = []
    with open(path, "rb") as f:
        for rec in StreamReader(f, skip_magic=False).records:
            if isinstance(rec, Metadata) and "created_utc" in rec.metadata:
                rec = dataclasses.replace(rec, metadata={**rec.metadata, "created_utc": "<wall clock>"})
            elif isinstance(rec, DataEnd):
                rec = dataclasses.replace(rec, data_section_crc=0)
            out.append(rec)
    return out


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("simlog")
    return run(tmp, "a"), run(tmp, "b")


def test_same_seed_gives_identical_log(two_runs):
    (a, _), (b, _) = two_runs
    ra, rb = mcap_records(a), mcap_records(b)
    assert len(ra) == len(rb) > 10
    for x, y in zip(ra, rb):
        assert x == y, type(x).__name__
    # The only byte differences are the creation time and the CRC over it.
    da, db = open(a, "rb").read(), open(b, "rb").read()
    assert len(da) == len(db)
    assert sum(p != q for p, q in zip(da, db)) <= 30


def test_other_seed_gives_another_run(tmp_path, two_runs):
    (a, sa), _ = two_runs
    c, sc = run(tmp_path, "c", seed=5)
    assert sa.goal_error_xy_m != sc.goal_error_xy_m
    assert mcap_records(a) != mcap_records(c)


def test_log_is_complete(two_runs):
    (path, summary), _ = two_runs
    reader = LogReader(path)
    assert reader.rig is not None and reader.rig.name == "small"
    meta = reader.metadata["sim"]
    assert meta["scenario"] == "paper" and meta["seed"] == "4" and meta["object"] == "box_cutter"
    assert json.loads(meta["scenario_config"])["start_height_m"] == pytest.approx(0.12)
    counts: dict[str, int] = {}
    truths, gel_truths, states = [], [], []
    last_stamp = 0
    for r in reader.records():
        counts[type(r).__name__] = counts.get(type(r).__name__, 0) + 1
        assert r.stamp_ns >= last_stamp
        last_stamp = r.stamp_ns
        if isinstance(r, GroundTruth):
            truths.append(r)
        elif isinstance(r, GelSightTruth):
            gel_truths.append(r)
        elif isinstance(r, RobotState):
            states.append(r)
        elif isinstance(r, CameraFrame):
            cam = reader.rig.camera(r.camera_id)
            assert r.rgb.shape == (cam.height, cam.width, 3)
            assert (r.depth_mm is not None) == cam.has_depth
        elif isinstance(r, GelSightFrame):
            assert r.image.shape == (480, 640, 3)
    assert counts == summary.counts
    assert counts["CameraFrame"] >= 2 * 6 and counts["RobotState"] > 30
    assert counts["GelSightFrame"] >= 2 and gel_truths
    # Ground truth: the object never moves; contact happens at the end, with the press depth configured.
    assert all(np.array_equal(t.world_T_obj, truths[0].world_T_obj) for t in truths)
    assert truths[-1].in_contact and not truths[0].in_contact
    deepest = max(float(g.depth_mm.max()) for g in gel_truths)
    # 1.0 mm configured; the descent is straight down while the gel is tilted by the play, so the deepest
    # point may gain a few µm on a slope.
    assert 0.5 <= deepest <= 1.0 * 1.01
    assert gel_truths[-1].mask.any()
    # Kinematics reports FK only: the robot's final z is the planned press, the truth's differs by play.
    z_fk = states[-1].world_T_hand[2, 3]
    assert abs(truths[-1].world_T_hand[2, 3] - z_fk) < 2e-3


def _touch_xy_error_mm(path: str, summary) -> float:
    """How far (xy, mm) the GelSight's true pose at the last contact lies from the planned contact point."""
    reader = LogReader(path)
    last = [r for r in reader.records() if isinstance(r, GroundTruth) and r.in_contact][-1]
    gel_xy = (last.world_T_hand @ reader.rig.hand_T_gel_matrix())[:2, 3]
    return 1e3 * float(np.linalg.norm(gel_xy - np.asarray(summary.contact_point_world_m)[:2]))


def test_oracle_replan_lands_the_touch_on_the_contact_point(tmp_path, two_runs):
    (open_path, open_summary), _ = two_runs
    out = tmp_path / "oracle.mcap"
    summary = record_sim_run(out, object_name="box_cutter", scenario="paper", seed=4,
                             rig=small_rig_path(tmp_path), scenario_overrides=SHORT, oracle_replan_at=50)
    goal_mm = 1e3 * float(np.linalg.norm(open_summary.goal_error_xy_m))
    assert goal_mm > 10, "seed 4 must plan a goal that misses, or this test proves nothing"
    # open loop, the touch lands where the planned goal was; replanned, within the play's reach (< 3 mm)
    assert _touch_xy_error_mm(open_path, open_summary) > 0.5 * goal_mm
    assert _touch_xy_error_mm(str(out), summary) < 3.0


def test_oracle_replan_outside_the_approach_is_rejected_before_writing(tmp_path):
    out = tmp_path / "never.mcap"
    with pytest.raises(ConfigError, match="oracle_replan_at: 101"):
        record_sim_run(out, scenario_overrides=SHORT, oracle_replan_at=101)
    assert not out.exists()
