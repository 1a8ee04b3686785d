"""The real cell's errors in the synthetic world: what is rendered (the truth) and what is recorded differ
by exactly the configured amounts, records come out in arrival order, and the perfect lab is untouched."""

import dataclasses

import numpy as np
import pytest

from vtloc.frontends.core.errors import ConfigError
from vtloc.frontends.core.records import CameraFrame, GroundTruth, RobotState
from vtloc.fusion.eval.metrics import pose_error_mm_deg
from vtloc.sim.world.cell import CellConfig, LatencyConfig, draw_cell_errors
from vtloc.sim.world.scenario import load_scenario
from vtloc.sim.world.world import SimWorld

SHORT = {"start_height_m": 0.3, "waypoints": 4, "hand_speed_mps": 0.2}


def test_the_cell_scenarios_turn_every_source_on_and_the_lab_none():
    assert set(load_scenario("cell").cell.active()) == set(CellConfig.sources())
    assert set(load_scenario("cell_hard").cell.active()) == set(CellConfig.sources())
    assert load_scenario("paper").cell.active() == ()
    only = load_scenario("cell").cell.only("latency")
    assert only.active() == ("latency",) and only.latency.per_camera_ms["rgbd"] == 66.0
    with pytest.raises(ValueError, match="unknown cell error source"):
        CellConfig().only("gremlins")


def test_nested_overrides_reach_two_levels_and_bad_values_are_refused_by_key():
    scen = load_scenario("paper").with_overrides(cell__latency__camera_ms=40.0)
    assert scen.cell.latency.camera_ms == 40.0 and scen.cell.active() == ("latency",)
    with pytest.raises(ConfigError, match=r"jitter_ms: must be a finite number in \[0, 15\], got nan"):
        load_scenario("paper").with_overrides(cell__latency__jitter_ms=float("nan"))
    with pytest.raises(ConfigError, match=r"rotation_deg"):
        load_scenario("paper").with_overrides(cell__hand_eye__rotation_deg=-1.0)


def test_mounts_and_intrinsics_are_off_by_exactly_the_configured_amounts(rig):
    cfg = load_scenario("cell").cell
    errors = draw_cell_errors(cfg, rig, seed=3)
    for nominal, true in zip(rig.cameras, errors.true_rig.cameras):
        e = pose_error_mm_deg(true.hand_T_cam.matrix(), nominal.hand_T_cam.matrix())
        # the translation is applied in the camera frame after the turn: its norm is exact
        assert e.rot_deg == pytest.approx(cfg.hand_eye.rotation_deg, abs=1e-9)
        delta = np.linalg.inv(nominal.hand_T_cam.matrix()) @ true.hand_T_cam.matrix()
        assert 1e3 * np.linalg.norm(delta[:3, 3]) == pytest.approx(cfg.hand_eye.translation_mm, abs=1e-9)
        assert abs(true.fx / nominal.fx - 1) == pytest.approx(cfg.intrinsics.focal_rel, abs=1e-12)
        assert np.hypot(true.cx - nominal.cx, true.cy - nominal.cy) == pytest.approx(cfg.intrinsics.principal_point_px)
    gel = pose_error_mm_deg(errors.true_rig.hand_T_gel_matrix(), rig.hand_T_gel_matrix())
    assert gel.rot_deg == pytest.approx(cfg.gel_mount.rotation_deg, abs=1e-9)
    assert errors.latency_ns == {"rgbd": 66_000_000, "wide": 40_000_000, "gelsight": 40_000_000}
    # the same seed draws the same errors, and a source's draw does not depend on which others are on
    again = draw_cell_errors(cfg.only("hand_eye"), rig, seed=3)
    assert np.array_equal(again.true_rig.cameras[0].hand_T_cam.matrix(), errors.true_rig.cameras[0].hand_T_cam.matrix())
    assert again.true_rig.cameras[0].fx == rig.cameras[0].fx


def test_the_lab_renders_and_records_the_same_rig(rig):
    errors = draw_cell_errors(CellConfig(), rig, seed=0)
    assert errors.true_rig == rig and errors.kinematics is None and errors.depth_scale == 1.0
    assert errors.true_hand(np.eye(4)) is not None and np.array_equal(errors.true_hand(np.eye(4)), np.eye(4))


def test_frames_carry_their_arrival_stamps_and_come_out_in_arrival_order(rig):
    latency = LatencyConfig(camera_ms=0.0, per_camera_ms={"rgbd": 66.0, "wide": 40.0}, jitter_ms=2.0)
    scen = load_scenario("ideal").with_overrides(**SHORT, cell__latency=latency)
    with SimWorld(scen, rig, "box_cutter", seed=1) as world:
        records = world.advance(2)
    stamps = [r.stamp_ns for r in records]
    assert stamps == sorted(stamps)                               # a host receives them in time order
    frames = [r for r in records if isinstance(r, CameraFrame)]
    truths = {r.stamp_ns for r in records if isinstance(r, GroundTruth)}
    for f in frames:
        exposure = world.exposure_of(f.camera_id, f.stamp_ns)
        assert exposure in truths                                 # rendered at an exposure tick ...
        late_ms = (f.stamp_ns - exposure) / 1e6                   # ... and stamped on arrival, late
        assert abs(late_ms - latency.per_camera_ms[f.camera_id]) < 4 * latency.jitter_ms + 1.0
    by_cam = {}
    for f in frames:
        by_cam.setdefault(f.camera_id, []).append(f.stamp_ns)
    assert all(np.all(np.diff(s) > 0) for s in by_cam.values())  # each stream in order
    assert any(isinstance(r, RobotState) for r in records)


def test_the_recorded_rig_claims_the_scenarios_uncertainty_and_the_truth_is_in_the_metadata(rig):
    scen = load_scenario("cell").with_overrides(**SHORT)
    with SimWorld(scen, rig, "box_cutter", seed=2, render_cameras=False) as world:
        assert world.rig.calibration_uncertainty == scen.rig_uncertainty
        assert world.rig.cameras[0].hand_T_cam == rig.cameras[0].hand_T_cam      # nominal numbers recorded
        assert world.true_rig.cameras[0].hand_T_cam != rig.cameras[0].hand_T_cam
        truth = world.metadata()["sim"]["cell_truth"]
        assert '"latency_ms": 66.0' in truth and "hand_T_cam_true" in truth
        assert len(world.clutter) == scen.cell.clutter.objects
        target = world.world_T_obj[:2, 3]
        for _mesh, pose in world.clutter:
            assert np.linalg.norm(pose[:2, 3] - target) > scen.cell.clutter.min_distance_m
    lab = dataclasses.replace(scen, cell=CellConfig(), rig_uncertainty=None)
    with SimWorld(lab, rig, "box_cutter", seed=2, render_cameras=False) as world:
        assert "cell_truth" not in world.metadata()["sim"]
        assert world.rig.calibration_uncertainty.camera("rgbd").hand_T_cam_sigma_mm == 0.05   # the lab's
