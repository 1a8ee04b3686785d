"""Bad measurements are rejected at the boundary with reasons; no evidence means under-constrained."""

import numpy as np
import pytest
import trimesh

from vtloc.frontends.core.errors import ConfigError, EstimatorError
from vtloc.frontends.core.measurements import CamPose, Heading, Tactile
from vtloc.frontends.core.poses import inverse, pose_distance_m_rad
from vtloc.frontends.core.records import RobotState
from vtloc.frontends.core.rig import load_rig
from vtloc.fusion.estimator.config import EstimatorConfig, load_estimator_config
from vtloc.fusion.estimator.estimator import Estimator
from vtloc.fusion.estimator.keyframes import KeyframeTrack
from vtloc.sim.standins.measurements import feed, make_descent
from vtloc.sim.world.cell import recorded_rig

RIG = recorded_rig(load_rig(), None)   # the synthetic measurements come from this exact rig: calibrated to a hair


@pytest.fixture(scope="module")
def scenario():
    return make_descent(RIG, n_states=12, seed=31)


def _started(sc, mode="fused"):
    est = Estimator(RIG, mode=mode)
    for state in sc.robot_states:
        est.add_robot_state(state)
    return est


def _reasons(est, kind):
    return [s["reason"] for s in est.diagnostics["skipped"] if s["kind"] == kind]


def test_nan_and_asymmetric_cam_pose_rejected(scenario):
    est = _started(scenario)
    good = scenario.cam_poses[0][0]
    nan_pose = CamPose(good.stamp_ns, good.camera_id, good.cam_T_obj.copy(), good.cov.copy(), 1.0, 1.0, True, "t")
    nan_pose.cam_T_obj[0, 3] = np.nan  # corrupted after construction: the estimator checks again
    asym = CamPose(good.stamp_ns, good.camera_id, good.cam_T_obj, good.cov.copy(), 1.0, 1.0, True, "t")
    asym.cov[0, 1] += 1e-3
    unconverged = CamPose(good.stamp_ns, good.camera_id, np.full((4, 4), np.nan), np.full((6, 6), np.nan),
                          np.nan, 0.0, False, "t", reason="LM diverged")
    unknown_cam = CamPose(good.stamp_ns, "thermal", good.cam_T_obj, good.cov, 1.0, 1.0, True, "t")
    assert not any(est.add_cam_pose(m) for m in (nan_pose, asym, unconverged, unknown_cam))
    reasons = _reasons(est, "cam_pose")
    assert "non-finite" in reasons[0]
    assert "not symmetric" in reasons[1]
    assert "not converged: LM diverged" in reasons[2]
    assert "thermal" in reasons[3]
    assert est.diagnostics["factors"].get("cam_pose", 0) == 0
    assert est.update().constrained is False


def test_bad_heading_and_touch_rejected(scenario):
    est = _started(scenario)
    h = scenario.headings[1][0]
    bad = Heading(h.stamp0_ns, h.stamp1_ns, h.camera_id, h.poe_px.copy(), h.cov_px2.copy(), True, "t")
    bad.cov_px2[0, 1] = 5.0
    invalid = Heading.invalid(h.stamp0_ns, h.stamp1_ns, h.camera_id, "t", "flow failed")
    same = Heading(h.stamp0_ns, h.stamp0_ns + 1, h.camera_id, h.poe_px, h.cov_px2, True, "t")
    assert not any(est.add_heading(m) for m in (bad, invalid, same))
    reasons = _reasons(est, "heading")
    assert "not symmetric" in reasons[0] and "flow failed" in reasons[1]
    assert "both frames fall on keyframe" in reasons[2]
    t = scenario.touch
    nan_touch = Tactile(t.stamp_ns, t.gel_T_obj, t.information.copy(), "textured", 1.0, 0.1, "t")
    nan_touch.information[2, 2] = np.nan
    no_contact = Tactile(t.stamp_ns, np.eye(4), np.zeros((6, 6)), "no_contact", 0.0, 0.0, "t", reason="no press")
    d1, d2 = est.add_tactile(nan_touch), est.add_tactile(no_contact)
    assert not d1.accepted and "non-finite" in d1.reason
    assert not d2.accepted and "no press" in d2.reason


def test_measurement_without_robot_state_rejected(scenario):
    est = _started(scenario)
    late = scenario.cam_poses[0][0]
    orphan = CamPose(late.stamp_ns + 10**9, late.camera_id, late.cam_T_obj, late.cov, 1.0, 1.0, True, "t")
    assert not est.add_cam_pose(orphan)
    assert "no forward kinematics at stamp" in _reasons(est, "cam_pose")[0]
    # out-of-order robot states are skipped, not fatal
    assert not est.add_robot_state(RobotState(0, scenario.robot_states[0].world_T_hand))
    assert "out of order" in _reasons(est, "robot_state")[0]


def test_no_vision_no_touch_is_under_constrained(scenario):
    est = _started(scenario)
    e = est.update()
    assert e.constrained is False and e.solver == "none"
    assert np.all(np.sqrt(np.diag(e.cov)) >= 100.0)
    assert e.predicted_contact_obj is None
    b = est.batch()
    assert b.constrained is False
    # a caller prior alone is still not evidence: reported unconstrained, with the prior's covariance
    prior_cov = np.diag([0.1] * 3 + [0.05] * 3) ** 2
    est2 = Estimator(RIG, object_prior=(scenario.world_T_obj, prior_cov))
    for state in scenario.robot_states:
        est2.add_robot_state(state)
    e2 = est2.update()
    assert e2.constrained is False
    np.testing.assert_allclose(e2.cov, prior_cov)


def test_predicted_contact_on_mesh(scenario):
    """With a mesh, the gel axis meets it where the synthetic descent aims (contact point (0, 0, 0.02))."""
    box = trimesh.creation.box((0.1, 0.06, 0.04))  # top face at z = 0.02 in obj
    est = Estimator(RIG, mode="fused", mesh=box)
    e = feed(est, scenario)[-1]
    assert e.constrained and e.predicted_contact_obj is not None
    np.testing.assert_allclose(e.predicted_contact_obj, [0.0, 0.0, 0.02], atol=2e-3)  # play-limited


def test_config_loading_is_strict(tmp_path):
    assert load_estimator_config() == EstimatorConfig()
    bad = tmp_path / "bad.yaml"
    bad.write_text("relinearize_treshold: 0.01\n")
    with pytest.raises(ConfigError, match="unknown key relinearize_treshold"):
        load_estimator_config(bad)
    bad.write_text("gate_probability: 1.5\n")
    with pytest.raises(ConfigError, match="gate_probability"):
        load_estimator_config(bad)
    with pytest.raises(EstimatorError, match="mode"):
        Estimator(RIG, mode="touch-only")


def test_measurements_between_keyframes_are_placed(scenario):
    """A newer frame promotes its robot state to a keyframe; an older one attaches with its FK offset."""
    from dataclasses import replace

    step = np.linalg.norm(scenario.robot_states[1].world_T_hand[:3, 3] - scenario.robot_states[0].world_T_hand[:3, 3])
    cfg = replace(EstimatorConfig(), keyframe_travel_m=1.5 * step)  # keyframes at states 0 and 2
    est = Estimator(RIG, cfg, mode="vision")
    for state in scenario.robot_states[:3]:
        est.add_robot_state(state)
    assert est.diagnostics["keyframes"] == 2
    M = RIG.camera("rgbd").hand_T_cam.matrix()

    def exact(i):
        cam_T_obj = inverse(scenario.true_world_T_hand[i] @ M) @ scenario.world_T_obj
        return CamPose(scenario.robot_states[i].stamp_ns, "rgbd", cam_T_obj, np.eye(6) * 1e-8, 1.0, 1.0, True, "t")

    assert est.add_cam_pose(exact(1))                          # between keyframes 0 and 2: FK offset
    assert est.diagnostics["factors"]["offset_measurements"] == 1
    est.add_robot_state(scenario.robot_states[3])               # 1 step of travel: not a keyframe itself
    assert est.add_cam_pose(exact(3))                           # newer than the last keyframe: promoted
    assert est.diagnostics["factors"]["promoted_keyframes"] == 1
    e = est.update()
    assert e.constrained and pose_distance_m_rad(scenario.world_T_obj, e.world_T_obj)[0] < 2e-3  # play-limited


def test_measurement_between_robot_states_uses_interpolated_fk(scenario):
    """A camera frame between two 125 Hz robot states, and one just past the newest, are still placed."""
    est = Estimator(RIG, mode="vision")
    s0, s1 = scenario.robot_states[0], scenario.robot_states[1]
    est.add_robot_state(s0)
    est.add_robot_state(s1)
    mid = (s0.stamp_ns + s1.stamp_ns) // 2
    m = scenario.cam_poses[0][0]
    inside = CamPose(mid, m.camera_id, m.cam_T_obj, m.cov, 1.0, 1.0, True, "t")
    ahead = CamPose(s1.stamp_ns + 5_000_000, m.camera_id, m.cam_T_obj, m.cov, 1.0, 1.0, True, "t")
    too_far = CamPose(s1.stamp_ns + 50_000_000, m.camera_id, m.cam_T_obj, m.cov, 1.0, 1.0, True, "t")
    assert est.add_cam_pose(inside) and est.add_cam_pose(ahead)
    assert not est.add_cam_pose(too_far)
    # the interpolated FK lies halfway between the two states; extrapolation continues the velocity
    track = KeyframeTrack(0.003, 1.0, 500_000, 16, 50_000_000, 20_000_000)
    track.buffer_state(s0.stamp_ns, s0.world_T_hand)
    track.buffer_state(s1.stamp_ns, s1.world_T_hand)
    t0, t1 = s0.world_T_hand[:3, 3], s1.world_T_hand[:3, 3]
    np.testing.assert_allclose(track.fk_at(mid)[:3, 3], 0.5 * (t0 + t1), atol=1e-12)
    step = s1.stamp_ns - s0.stamp_ns
    np.testing.assert_allclose(track.fk_at(s1.stamp_ns + step // 2)[:3, 3], t1 + 0.5 * (t1 - t0), atol=1e-9)


def test_a_skip_is_warned_once_and_only_by_the_estimator_asked_to(scenario, caplog):
    """The pipeline's modes see the same inputs: only its first estimator warns, each kind once; every skip
    is in the diagnostics of each."""
    import logging

    h = scenario.headings[1][0]
    invalid = Heading.invalid(h.stamp0_ns, h.stamp1_ns, h.camera_id, "t", "flow failed")
    loud, quiet = _started(scenario), Estimator(RIG, mode="vision", warn_skips=False)
    for state in scenario.robot_states:
        quiet.add_robot_state(state)
    with caplog.at_level(logging.DEBUG, logger="vtloc.fusion.estimator.estimator"):
        for est in (loud, quiet, loud):
            est.add_heading(invalid)
    warned = [r for r in caplog.records if r.levelno == logging.WARNING and "flow failed" in r.getMessage()]
    assert len(warned) == 1
    assert len(_reasons(loud, "heading")) == 2 and len(_reasons(quiet, "heading")) == 1
