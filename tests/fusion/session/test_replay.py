"""The fused pipeline on a short sim run, and its replay (fast: ideal scenario, 30 cm approach, no touch)."""

import numpy as np
import pytest

from vtloc.frontends.core.poses import make_pose
from vtloc.fusion.eval.metrics import pose_error_mm_deg
from vtloc.fusion.session.fused import FusedOptions, SimTrial, run_fused_session
from vtloc.fusion.session.profile import load_session_profile
from vtloc.fusion.session.replay import replay_log, settings_from

SHORT = {"start_height_m": 0.3, "waypoints": 10, "hand_speed_mps": 0.2}


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    path = tmp_path_factory.mktemp("pipeline") / "short.mcap"
    options = FusedOptions.from_profile(load_session_profile("demo"), servo=False, touch=False, color_encoding="raw")
    result = run_fused_session(SimTrial("box_cutter", "ideal", seed=0, scenario_overrides=SHORT), options, out=path)
    return result, path


def test_short_run_gives_a_constrained_accurate_estimate(live):
    result, _ = live
    for mode in ("vision", "fused"):
        est = result.final[mode]
        assert est.constrained, mode
        err = result.scores["modes"][mode]["world"]
        # ideal scenario: exact images; edge fits at 15-30 cm are good to a few mm and degrees
        assert err["trans_mm"] < 3.0 and err["rot_deg"] < 2.0, (mode, err)
        sigma_mm = 1e3 * np.sqrt(np.diag(est.cov)[3:])
        assert np.all(sigma_mm < 5.0), sigma_mm
    assert result.diagnostics["cam_poses"]["trusted"]
    floor = result.scores["play_floor"]          # the ideal scenario has no wrist play
    assert floor["trans_mm"] < 0.01 and floor["rot_deg"] < 0.01, floor
    assert result.diagnostics["headings"]["valid"] > 0


def test_replay_matches_the_live_run_and_reports_missing_gelsight(live, tmp_path):
    result, path = live
    summary = replay_log(path, tmp_path / "out.mcap").to_json()
    live_T = result.final["fused"].world_T_obj
    err = pose_error_mm_deg(np.asarray(summary["world_T_obj"]), live_T)
    assert err.trans_mm < 0.5 and err.rot_deg < 0.3, err
    assert summary["constrained"]
    assert np.asarray(summary["cov"]).shape == (6, 6)
    assert len(summary["predicted_contact_obj"]) == 3
    assert "trans_mm" in summary and summary["trans_mm"] < 3.0
    # the approach-only log has no GelSight stream: the replay says so
    assert any("gelsight" in line for line in summary["diagnostics"]["missing"])
    from vtloc.fusion.log.reader import LogReader

    with LogReader(tmp_path / "out.mcap") as reader:
        topics = reader.topics()
    assert any(t.startswith("/estimate/") for t in topics)
    assert _chunk_compressions(tmp_path / "out.mcap") == {"lz4"}      # the replay's default
    assert any(t.startswith("/camera/") for t in topics) or len(topics) > 5


def _chunk_compressions(path) -> set[str]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return {c.compression for c in make_reader(f).get_summary().chunk_indexes}


def test_under_constrained_run_is_reported_as_such():
    # no frontends at all: the estimate must not claim a pose
    from vtloc.frontends.core.records import RobotState
    from vtloc.frontends.core.rig import load_rig
    from vtloc.frontends.objects.library import load_object
    from vtloc.fusion.estimator.config import EstimatorConfig
    from vtloc.fusion.pipeline.pipeline import Pipeline
    from vtloc.fusion.pipeline.settings import PipelineSettings

    p = Pipeline(load_rig(), load_object("box_cutter"), EstimatorConfig(),
                 settings=PipelineSettings(poe=False, edges=False, touch=False))
    for k in range(20):
        p.consume(RobotState(1_000_000_000 + k * 8_000_000, make_pose(np.eye(3), [0.5, 0.0, 0.5 - 0.002 * k]),
                             np.zeros(6)))
    final = p.finish()
    assert all(not e.constrained for e in final.values())
    assert np.all(np.diag(final["fused"].cov) > 1.0)


def test_replay_of_a_log_with_dropped_frames_reports_the_gap(live, tmp_path):
    from vtloc.frontends.core.records import CameraFrame
    from vtloc.fusion.log.reader import LogReader
    from vtloc.fusion.log.writer import LogWriter

    _, path = live
    damaged = tmp_path / "damaged.mcap"
    with LogReader(path) as reader, LogWriter(damaged, rig=reader.rig, metadata=reader.metadata,
                                              color_encoding="raw") as writer:
        wide = 0
        for rec in reader.records():
            if isinstance(rec, CameraFrame) and rec.camera_id == "wide":
                wide += 1
                if 5 <= wide < 11:          # six wide frames lost in a row
                    continue
            writer.write(rec)
    from dataclasses import replace

    edges_only = replace(load_session_profile("demo").pipeline, poe=False)   # edges suffice
    summary = replay_log(damaged, tmp_path / "out.mcap", settings=edges_only).to_json()
    gaps = summary["diagnostics"]["streams"]["gaps"]
    assert gaps["camera/wide"]["count"] == 1 and gaps["camera/wide"]["missing_records"] == 6, gaps
    assert any("camera/wide" in line and "gap" in line for line in summary["diagnostics"]["missing"])
    assert summary["constrained"] and summary["trans_mm"] < 3.0


def test_headings_computed_ahead_give_the_inline_estimate(live, tmp_path):
    """The replay schedules and computes POE headings on other threads (three here, finishing out of
    order); the estimate is the same as the pipeline's own, inline, on the same log."""
    from vtloc.frontends.objects.library import load_object
    from vtloc.fusion.log.reader import LogReader
    from vtloc.fusion.pipeline.pipeline import Pipeline

    _, path = live
    summary = replay_log(path, tmp_path / "out.mcap", heading_workers=3, compression="zstd").to_json()
    ahead = summary["headings_ahead"]
    assert ahead["computed"] > 0 and ahead["missed"] == 0 and ahead["workers"] == 3, ahead
    with LogReader(path) as reader:
        est_cfg, settings = settings_from(reader.metadata)
        inline = Pipeline(reader.rig, load_object("box_cutter"), est_cfg, settings=settings)
        for record in reader.records():
            inline.consume(record)
    final = inline.finish()
    assert summary["diagnostics"]["headings"]["total"] == len(inline.headings) == ahead["computed"]
    np.testing.assert_allclose(np.asarray(summary["world_T_obj"]), final["fused"].world_T_obj, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(summary["cov"]), final["fused"].cov, rtol=1e-6, atol=1e-12)
    assert _chunk_compressions(tmp_path / "out.mcap") == {"zstd"}
