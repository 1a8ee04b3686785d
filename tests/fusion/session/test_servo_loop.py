"""The paper's 100-waypoint POE servo schedule, closed-loop on a small exact planar world."""

import dataclasses
from itertools import pairwise

import numpy as np
import pytest

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.core.rig import load_rig
from vtloc.fusion.session.servo import OracleTarget, POECorrector, ServoSchedule, run_servo
from vtloc.sim.standins.planar_world import PlanarServoWorld
from vtloc.sim.world.scenario import load_scenario


def small_rig(scale: int = 4):
    """The paper's rig with images shrunk ``scale`` times (same fields of view), undistorted, for speed."""
    rig = load_rig()
    cams = []
    for c in rig.cameras:
        cams.append(dataclasses.replace(
            c, width=c.width // scale, height=c.height // scale, fx=c.fx / scale, fy=c.fy / scale,
            cx=(c.cx + 0.5) / scale - 0.5, cy=(c.cy + 0.5) / scale - 0.5, distortion=(0.0,) * 5))
    return dataclasses.replace(rig, cameras=cams)


@pytest.fixture(scope="module")
def setup():
    return small_rig(), load_scenario("paper")


def test_improved_poe_servo_corrects_a_large_goal_error(setup):
    rig, scenario = setup
    target = np.array([0.52, -0.03, 0.0])
    err = np.array([0.08, -0.07])
    world = PlanarServoWorld(scenario, rig, target, err, seed=3, texture_px=2048)
    result = run_servo(world, POECorrector(rig, "improved", OracleTarget(target)))
    assert [c.waypoint for c in result.corrections] == [40, 80]
    after_40 = np.linalg.norm((result.corrections[0].goal_after - target)[:2])
    after_80 = np.linalg.norm((result.corrections[1].goal_after - target)[:2])
    assert after_40 < 0.2 * np.linalg.norm(err)          # 106 mm → under 21 mm at the first correction
    assert after_80 < 0.006                              # and a few mm at the second (160×120 images)
    assert result.final_error_m < 0.008
    assert world.waypoint == 100


def test_schedule_and_bad_method(setup):
    rig, _ = setup
    with pytest.raises(InputError, match="paper"):
        POECorrector(rig, "fused", OracleTarget([0.5, 0.0, 0.0]))
    assert ServoSchedule().windows == ((20, 40), (60, 80))


def test_paper_pairs_span_the_window_by_travel(setup):
    """The paper's Algorithm 1 runs across each ~10 cm of travel in a tracking window (its window), the
    whole window when shorter, or on every consecutive pair when the span is None."""
    rig, _ = setup

    def frames(n, step_m):
        out = []
        for i in range(n):
            fk = np.eye(4)
            fk[2, 3] = 1.0 - i * step_m
            out.append((None, fk, None))
        return out

    obs = OracleTarget([0.5, 0.0, 0.0])
    spans = POECorrector(rig, "paper", obs)._paper_pairs(frames(61, 0.0033))      # 20 cm at 3.3 mm a frame
    assert spans == [(0, 30), (30, 60)]
    assert POECorrector(rig, "paper", obs)._paper_pairs(frames(10, 0.0033)) == [(0, 9)]
    consecutive = POECorrector(rig, "paper", obs, paper_span_m=None)._paper_pairs(frames(5, 0.0033))
    assert consecutive == [(0, 1), (1, 2), (2, 3), (3, 4)]


def test_paper_spans_shorten_where_a_10cm_span_would_break_the_flow(setup):
    """Flow breaks beyond a 1.2× scale change: closer in, the window is cut into more
    spans, each within that ratio of camera-to-table range; far out the 10 cm spans stay."""
    rig, _ = setup
    cam = rig.cameras[0]

    def frames(z0, z1, n=61):
        out = []
        for z in np.linspace(z0, z1, n):
            fk = np.eye(4)
            fk[2, 3] = z
            out.append((None, fk, None))
        return out

    def ranges(fr):
        return [(fk @ cam.hand_T_cam.matrix())[2, 3] for _, fk, _ in fr]

    obs = OracleTarget([0.5, 0.0, 0.0])
    bounded = POECorrector(rig, "paper", obs)
    far = frames(1.0, 0.8)
    assert bounded._paper_pairs(far, cam) == [(0, 30), (30, 60)]          # 1.13-1.15× per span: unchanged
    near = frames(0.45, 0.25)
    r = ranges(near)
    spans = bounded._paper_pairs(near, cam)
    assert len(spans) >= 4 and spans[0][0] == 0 and spans[-1][1] == 60
    assert all(b == c for (_, b), (c, _) in pairwise(spans))            # contiguous, non-overlapping
    assert max(r[a] / r[b] for a, b in spans) < 1.2 * 1.02               # within the bound (frame rounding)
    unbounded = POECorrector(rig, "paper", obs, paper_max_scale=None)
    assert unbounded._paper_pairs(near, cam) == [(0, 30), (30, 60)]
    with pytest.raises(InputError, match="paper_max_scale"):
        POECorrector(rig, "paper", obs, paper_max_scale=1.0)


def test_paper_corrections_of_the_two_cameras_are_a_plain_mean(setup):
    """The paper's method averages its cameras' corrections; the improved one weights them by covariance."""
    from vtloc.frontends.poe.servo_correction import CameraCorrection
    from vtloc.fusion.session.servo import TrackedWindow

    rig, _ = setup
    given = {rig.cameras[0].name: CameraCorrection(rig.cameras[0].name, np.array([0.004, 0.0, 0.0]), np.eye(2) * 1e-6),
             rig.cameras[1].name: CameraCorrection(rig.cameras[1].name, np.array([0.0, 0.002, 0.0]), np.eye(2) * 1e-4)}
    window = TrackedWindow(20, 40)
    for cam in rig.cameras:
        window.frames[cam.name] = [None, None]
    goal = np.array([0.5, 0.0, 0.02])
    for method, expected in (("paper", [0.002, 0.001]), ("improved", None)):
        corrector = POECorrector(rig, method, OracleTarget(goal))
        corrector.camera_correction = lambda cam, frames: (given[cam.name], {})
        c = corrector.correct(window, goal)
        if expected is not None:
            np.testing.assert_allclose(c.delta_world[:2], expected)
        else:   # the first camera's 100x information dominates
            np.testing.assert_allclose(c.delta_world[:2], [0.004 * 100 / 101, 0.002 / 101], rtol=1e-6)
