"""``vtloc bench servo --estimator fused``: the summary's keys and figures, and one cheap fused trial."""

import argparse

import numpy as np
import pytest

from vtloc.fusion.bench import servo as bench_servo
from vtloc.fusion.bench.servo_fused import run_fused_trial, summarize, trial_summary

# A short approach in the exact world: 0.3 m from start, 10 waypoints (windows 2-4 and 6-8).
SHORT = {"start_height_m": 0.3, "waypoints": 10, "hand_speed_mps": 0.2}
GOAL_OFF_M = (0.02, -0.015)          # 25 mm off the contact point


def _servo(target, goal_offsets_m, fk_offset_m, play_m):
    target = np.asarray(target, dtype=np.float64)
    fk = target + np.r_[fk_offset_m, 0.002]
    return {"target": target.tolist(), "initial_goal": (target + np.r_[goal_offsets_m[0], 0.0]).tolist(),
            "goal_choices": [{"waypoint": 40, "source": "poe",
                              "goal": (target + np.r_[goal_offsets_m[1], 0]).tolist()}],
            "final_fk_position": fk.tolist(), "final_position": (fk + np.r_[play_m, 0.0]).tolist(),
            "final_xy_error_mm": 1e3 * float(np.linalg.norm(np.asarray(fk_offset_m) + play_m))}


def test_trial_summary_splits_goal_error_and_play():
    servo = _servo([0.5, 0.0, 0.0], [(0.08, -0.05), (0.003, 0.0)], (0.0003, 0.0004), np.array([0.0006, 0.0008]))
    t = trial_summary(servo, seed=3, wall_s=1.0)
    assert t["seed"] == 3
    assert t["initial_error_mm"] == pytest.approx([80.0, -50.0])
    assert t["windows"][0]["goal_error_mm"] == pytest.approx([3.0, 0.0])
    assert t["goal_error_mm"] == pytest.approx(0.5)          # the 3-4-5 triangle, in tenths of a mm
    assert t["play_offset_mm"] == pytest.approx(1.0)
    assert t["final_error_mm"] == pytest.approx(1.5)
    assert t["final_error_xy_mm"] == pytest.approx([0.9, 1.2])


def test_summarize_gives_the_poe_bench_keys():
    rng = np.random.default_rng(0)
    trials = [trial_summary(_servo([0.5, 0.0, 0.0], [(0.05, 0.05), (0.0, 0.0)], rng.normal(0, 1e-3, 2),
                                   rng.normal(0, 1e-3, 2)), seed=i, wall_s=1.0) for i in range(7)]
    s = summarize(trials)
    errs = [t["final_error_mm"] for t in trials]
    assert s["trials"] == 7 and s["per_trial"] == trials
    assert s["median_mm"] == pytest.approx(np.median(errs), abs=1e-3)
    assert s["max_mm"] == pytest.approx(max(errs), abs=1e-3)
    assert s["goal_error_median_mm"] == pytest.approx(np.median([t["goal_error_mm"] for t in trials]), abs=1e-3)
    with pytest.raises(ValueError):
        summarize([])


def test_bench_accepts_the_fused_estimator():
    p = argparse.ArgumentParser()
    bench_servo.add_arguments(p)
    args = p.parse_args(["--estimator", "fused", "--trials", "2", "--hand-speed", "0.25"])
    assert args.estimator == "fused" and args.hand_speed == 0.25 and args.modes == "fused"


def test_one_cheap_fused_trial():
    """The plumbing end to end on a short exact approach with a 25 mm goal error.

    The ideal world has no play, so the true TCP is the FK one (play offset exactly 0). The bound: the
    servo must at least halve the 25 mm initial error; a goal left where it was planned, or a correction
    of the wrong sign, fails it.
    """
    overrides = {**SHORT, "goal_error__fixed_m": GOAL_OFF_M}
    t = run_fused_trial("ideal", seed=0, scenario_overrides=overrides)
    assert t["initial_error_mm"] == pytest.approx([20.0, -15.0], abs=1e-6)
    # the two windows, then vtloc's final fused replan at 90 % of the approach
    assert [w["waypoint"] for w in t["windows"]] == [4, 8, 9]
    assert all(w["source"] in ("fused", "poe") for w in t["windows"])
    assert t["play_offset_mm"] == 0.0
    assert np.isfinite(t["final_error_mm"]) and t["final_error_mm"] < 12.5
    s = summarize([t])
    assert {"median_mm", "max_mm", "trials", "per_trial"} <= set(s)


def test_fused_bench_writes_the_poe_bench_json(monkeypatch, tmp_path):
    """The CLI path with the session stubbed out: seeds in order, overrides passed on, the JSON keys."""
    import json

    from vtloc.fusion.bench import servo_fused as bench_servo_fused

    calls = []

    def fake_trial(scenario, seed, *, obj=None, modes=("fused",), scenario_overrides=None, estimator_overrides=None,
                   hook_replans=()):
        calls.append((seed, modes, scenario_overrides, estimator_overrides, hook_replans))
        return trial_summary(_servo([0.5, 0.0, 0.0], [(0.05, 0.0), (0.0, 0.0)], (0.001 * seed, 0.0),
                                    np.zeros(2)), seed, 1.0)

    monkeypatch.setattr(bench_servo_fused, "run_fused_trial", fake_trial)
    p = argparse.ArgumentParser()
    bench_servo.add_arguments(p)
    out = tmp_path / "servo.json"
    args = p.parse_args(["--estimator", "fused", "--trials", "3", "--seed", "5", "--hand-speed", "0.25",
                         "--keyframe-travel", "0.01", "--replan-at", "90", "--json", str(out)])
    assert bench_servo.run(args) == 0
    assert [c[0] for c in calls] == [5, 6, 7]
    assert calls[0][1] == ("fused",) and calls[0][2] == {"hand_speed_mps": 0.25}
    assert calls[0][3] == {"keyframe_travel_m": 0.01} and calls[0][4] == (90,)
    s = json.loads(out.read_text())["methods"]["fused"]
    assert s["trials"] == 3 and s["median_mm"] == pytest.approx(6.0) and s["max_mm"] == pytest.approx(7.0)


def test_replan_at_defaults_to_vtlocs_final_replan_and_none_is_the_papers_schedule(monkeypatch, tmp_path):
    import json

    from vtloc.fusion.bench import servo_fused as bench_servo_fused

    assert bench_servo.parse_replans(None) is None
    assert bench_servo.parse_replans("none") == () and bench_servo.parse_replans("85, 95") == (85, 95)
    with pytest.raises(argparse.ArgumentTypeError, match="'x'"):
        bench_servo.parse_replans("x")
    seen = []

    def fake_trial(scenario, seed, *, hook_replans=None, **_):
        seen.append(hook_replans)
        return trial_summary(_servo([0.5, 0.0, 0.0], [(0.05, 0.0), (0.0, 0.0)], (0.0, 0.0), np.zeros(2)), seed, 1.0)

    monkeypatch.setattr(bench_servo_fused, "run_fused_trial", fake_trial)
    p = argparse.ArgumentParser()
    bench_servo.add_arguments(p)
    for extra, passed, recorded in (([], None, [90]), (["--replan-at", "none"], (), [])):
        out = tmp_path / "servo.json"
        assert bench_servo.run(p.parse_args(["--estimator", "fused", "--trials", "1", "--json", str(out), *extra])) == 0
        assert seen[-1] == passed and json.loads(out.read_text())["hook_replans"] == recorded


def test_a_late_fused_replan_refines_but_never_follows_a_jump():
    from types import SimpleNamespace

    from vtloc.frontends.core.poses import make_pose
    from vtloc.fusion.session.fused import FusedGoal
    from vtloc.fusion.session.servo import LATE_REPLAN_MAX_MOVE_M

    est = SimpleNamespace(world_T_obj=make_pose(t=(0.5, 0.0, 0.0)), cov=np.eye(6) * 1e-8, constrained=True)
    from vtloc.frontends.core.rig import load_rig

    pipeline = SimpleNamespace(latest=lambda mode: est, screen=SimpleNamespace(trusted=True), rig=load_rig())
    goal = FusedGoal(pipeline, contact_obj=(0.01, 0.0, 0.01), poe_corrector=None)
    near = np.array([0.511, 0.0005, 0.02])          # 1.1 mm from the fused contact point (0.51, 0, ·)
    np.testing.assert_allclose(goal(90, near, None, None)[:2], [0.51, 0.0], atol=1e-12)
    far = np.array([0.51 + 2 * LATE_REPLAN_MAX_MOVE_M, 0.0, 0.02])
    np.testing.assert_array_equal(goal(90, far, None, None), far)
    assert goal.choices[-1]["source"] == "kept" and goal.choices[-1]["refused_move_mm"] == pytest.approx(10.0)
    # a window's replan is not capped: the first fused goal may be far from the POE one
    np.testing.assert_allclose(goal(80, far, np.eye(2), object())[:2], [0.51, 0.0], atol=1e-12)


def test_a_fused_goal_outside_the_workspace_is_refused_and_the_goal_kept():
    from types import SimpleNamespace

    from vtloc.frontends.core.poses import make_pose
    from vtloc.frontends.core.rig import load_rig
    from vtloc.fusion.estimator.estimator import Estimate
    from vtloc.fusion.session.fused import FusedGoal

    def goal_hook(world_T_obj):
        est = Estimate(world_T_obj, np.eye(6) * 1e-8, True, None, "fused", "isam2", 0)
        pipe = SimpleNamespace(latest=lambda mode: est, screen=SimpleNamespace(trusted=True), rig=load_rig())
        return FusedGoal(pipe, [0.0, 0.0, 0.02], poe_corrector=None)

    planned = np.array([0.5, 0.0, 0.03])
    gone = goal_hook(make_pose(np.eye(3), [11.8, -13.6, -196.4]))        # the estimate of a bad solve
    np.testing.assert_array_equal(gone(50, planned, None, window=object()), planned)
    assert gone.choices[-1]["source"] == "kept" and "outside the workspace box" in gone.choices[-1]["refused"]
    near = goal_hook(make_pose(np.eye(3), [0.52, 0.01, 0.0]))
    np.testing.assert_allclose(near(50, planned, None, window=object()), [0.52, 0.01, 0.03])
    assert near.choices[-1]["source"] == "fused"


class _LineWorld:
    """A stand-in world: records the waypoints advanced to and the replans."""

    def __init__(self):
        self.initial_goal = np.zeros(3)
        self.target_world_xyz = np.array([0.01, 0.0, 0.0])
        self.tracking, self.waypoint, self.log = False, 0, []

    def advance(self, k):
        self.log.append(("advance", k))
        self.waypoint = k
        return []

    def replan(self, goal, from_waypoint):
        self.log.append(("replan", from_waypoint, np.round(goal, 6).tolist()))

    def final_position(self):
        return self.goal_at_end

    @property
    def goal_at_end(self):
        return np.array(next(e[2] for e in reversed(self.log) if e[0] == "replan"))


class _NoCorrection:
    def correct(self, window, goal):
        from vtloc.fusion.session.servo import Correction

        return Correction(window.last, goal, goal, np.zeros(3), None, {})


def test_hook_replans_come_after_the_windows_and_steer_the_end():
    from vtloc.fusion.session.servo import ServoSchedule, run_servo

    seen = []

    def hook(k, goal, cov, window):
        seen.append((k, window is None))
        return np.array([0.001 * k, 0.0, 0.0]) if window is None else goal

    world = _LineWorld()
    r = run_servo(world, _NoCorrection(), ServoSchedule(hook_replans=(90, 95)), goal_hook=hook)
    assert seen == [(40, False), (80, False), (90, True), (95, True)]
    assert [e for e in world.log if e[0] == "replan"][-2:] == [("replan", 90, [0.09, 0.0, 0.0]),
                                                               ("replan", 95, [0.095, 0.0, 0.0])]
    assert world.log[-1] == ("advance", 100)
    assert r.final_error_m == pytest.approx(0.085)
    # without a hook the extra replans are not used: the paper's schedule
    world = _LineWorld()
    run_servo(world, _NoCorrection(), ServoSchedule(hook_replans=(90,)))
    assert [e[1] for e in world.log if e[0] == "advance"] == [20, 40, 60, 80, 100]
