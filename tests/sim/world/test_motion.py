"""Approach motion: the plan, replanning, clocks, and wrist play statistics (no rendering)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vtloc.frontends.core.errors import ConfigError
from vtloc.frontends.core.poses import inverse
from vtloc.frontends.core.records import CameraFrame, GroundTruth, RobotState
from vtloc.frontends.core.rig import load_rig
from vtloc.sim.world.motion import SIM_EPOCH_NS, ApproachMotion
from vtloc.sim.world.scenario import load_scenario
from vtloc.sim.world.world import SimWorld

GOAL = np.array([0.5, 0.02, 0.014])


def play_rotvecs_camera(world: SimWorld, records, camera: str) -> np.ndarray:
    """Per camera frame: the rotation (rotvec, rad) between the true and the kinematic camera pose."""
    fk_by_stamp = {}
    last_fk = None
    out = []
    for r in records:
        if isinstance(r, RobotState):
            last_fk = r.world_T_hand
            fk_by_stamp[r.stamp_ns] = last_fk
        elif isinstance(r, GroundTruth):
            # FK orientation is constant on the vertical approach, so the latest robot state's rotation is
            # the kinematic one at this stamp; its position does not enter the rotation.
            fk = fk_by_stamp.get(r.stamp_ns, last_fk)
            cam_fk = world.camera_pose(camera, fk)
            cam_true = world.camera_pose(camera, r.world_T_hand)
            out.append(Rotation.from_matrix((inverse(cam_fk) @ cam_true)[:3, :3]).as_rotvec())
    return np.array(out)


def test_paper_run_play_has_configured_std():
    scen = load_scenario("paper")
    with SimWorld(scen, load_rig(), "box_cutter", seed=3, render_cameras=False) as world:
        records = world.advance(scen.waypoints)
        rv = play_rotvecs_camera(world, records, "wide")
    assert len(rv) > 250          # one per camera frame over the 1 m approach
    std_deg = np.rad2deg(rv.std(axis=0))
    # Per axis within 10 % of play_deg; the pooled estimate (≈900 samples) is tighter still.
    assert np.all(np.abs(std_deg / scen.play.play_deg - 1) < 0.10), std_deg
    assert abs(np.rad2deg(np.sqrt((rv**2).mean())) / scen.play.play_deg - 1) < 0.06
    assert np.abs(np.rad2deg(rv.mean(axis=0))).max() < 0.05     # zero-mean


def test_play_is_a_rotation_about_the_wrist_centre():
    scen = load_scenario("paper").with_overrides(play__play_deg=1.0)
    motion = ApproachMotion(scen, load_rig(), GOAL, np.random.default_rng(0))
    for tick in motion.advance(5):
        if not tick.cameras:
            continue
        wrist_fk = tick.world_T_hand_fk @ np.array([0, 0, -scen.play.lever_m, 1.0])
        wrist_true = tick.world_T_hand_true @ np.array([0, 0, -scen.play.lever_m, 1.0])
        np.testing.assert_allclose(wrist_true, wrist_fk, atol=1e-12)   # the pivot does not move
        # The TCP swings on the lever: in the hand frame it moves by (R - I)·(0, 0, L).
        R = Rotation.from_rotvec(tick.play_rotvec).as_matrix()
        shift_hand = (R - np.eye(3)) @ [0.0, 0.0, scen.play.lever_m]
        shift_world = tick.world_T_hand_true[:3, 3] - tick.world_T_hand_fk[:3, 3]
        np.testing.assert_allclose(shift_world, tick.world_T_hand_fk[:3, :3] @ shift_hand, atol=1e-12)
        np.testing.assert_allclose(tick.world_T_hand_fk[:3, :3].T @ tick.world_T_hand_true[:3, :3], R, atol=1e-12)


def test_drift_adds_slow_correlated_play():
    scen = load_scenario("paper").with_overrides(play__play_deg=0.0, play__drift_deg=0.5, play__drift_length_m=0.3)
    motion = ApproachMotion(scen, load_rig(), GOAL, np.random.default_rng(1))
    rv = np.array([t.play_rotvec for t in motion.advance(scen.waypoints) if t.cameras])
    step = np.abs(np.diff(rv, axis=0)).mean()
    assert step < 0.1 * np.abs(rv).mean()            # slow: frame-to-frame change is small
    assert np.rad2deg(rv.std(axis=0)).max() > 0.15   # but it does wander


def test_ideal_true_equals_fk_and_plan_reaches_goal():
    scen = load_scenario("ideal")
    rig = load_rig()
    motion = ApproachMotion(scen, rig, GOAL, np.random.default_rng(0))
    ticks = motion.advance(scen.waypoints)
    for t in ticks:
        np.testing.assert_array_equal(t.world_T_hand_true, t.world_T_hand_fk)
    start = ticks[0].world_T_hand_fk[:3, 3]
    np.testing.assert_allclose(start, GOAL + np.array([0, 0, scen.start_height_m]), atol=1e-12)
    np.testing.assert_allclose(motion.position, GOAL + np.array([0, 0, scen.touch.standoff_mm / 1000]), atol=1e-12)
    # Between ticks the last one lies less than one robot period of travel before the end.
    gap = np.linalg.norm(ticks[-1].world_T_hand_fk[:3, 3] - motion.position)
    assert gap <= scen.hand_speed_mps / scen.robot_rate_hz + 1e-12
    # The hand looks down: its z axis is world -z.
    np.testing.assert_allclose(ticks[0].world_T_hand_fk[:3, 2], [0, 0, -1], atol=1e-15)
    # Clocks: integer stamps from the fixed epoch, robot at its rate, cameras at theirs, in order.
    stamps = [t.stamp_ns for t in ticks]
    assert stamps[0] == SIM_EPOCH_NS and stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    duration = (stamps[-1] - stamps[0]) / 1e9
    assert duration == pytest.approx((scen.start_height_m - scen.touch.standoff_mm / 1000) / scen.hand_speed_mps,
                                     abs=0.01)
    n_robot = sum(t.robot for t in ticks)
    n_cam = sum("rgbd" in t.cameras for t in ticks)
    assert n_robot == pytest.approx(duration * scen.robot_rate_hz, abs=2)
    assert n_cam == pytest.approx(duration * rig.camera("rgbd").rate_hz, abs=2)


def test_replan_bends_only_the_remaining_waypoints():
    scen = load_scenario("ideal")
    motion = ApproachMotion(scen, load_rig(), GOAL, np.random.default_rng(0))
    motion.advance(40)
    before = motion.positions.copy()
    new_goal = GOAL + np.array([0.03, -0.02, 0.0])
    motion.replan(new_goal, from_waypoint=40)
    np.testing.assert_array_equal(motion.positions[:41], before[:41])
    standoff = np.array([0, 0, scen.touch.standoff_mm / 1000])
    np.testing.assert_allclose(motion.positions[-1], new_goal + standoff, atol=1e-12)
    steps = np.diff(motion.positions[40:], axis=0)
    np.testing.assert_allclose(steps, np.broadcast_to(steps[0], steps.shape), atol=1e-12)   # even, straight
    motion.advance(100)
    np.testing.assert_allclose(motion.position, motion.positions[-1], atol=1e-12)
    with pytest.raises(ConfigError, match="from_waypoint"):
        motion.replan(GOAL, from_waypoint=100)
    with pytest.raises(ConfigError, match="to_waypoint"):
        motion.advance(101)


def test_world_records_follow_the_motion_without_rendering():
    scen = load_scenario("paper")
    with SimWorld(scen, load_rig(), "box_cutter", seed=5, render_cameras=False) as world:
        recs = world.advance(3)
        world.replan(world.goal + np.array([0.01, 0.0, 0.0]))
        recs += world.advance(4)
    assert not any(isinstance(r, CameraFrame) for r in recs)
    truths = [r for r in recs if isinstance(r, GroundTruth)]
    states = [r for r in recs if isinstance(r, RobotState)]
    assert truths and states
    for t in truths:
        np.testing.assert_array_equal(t.world_T_obj, world.world_T_obj)
        assert not t.in_contact
    # Robot states report FK: exactly on the plan, straight down, no play.
    for s in states:
        np.testing.assert_allclose(s.world_T_hand[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-15)
    # The seed fixes the goal error, and the goal error stays within the scenario's range.
    assert np.all(np.abs(world.goal_error_xy) <= scen.goal_error.random_max_m)
    with SimWorld(scen, load_rig(), "box_cutter", seed=5, render_cameras=False) as again:
        np.testing.assert_array_equal(again.goal_error_xy, world.goal_error_xy)
