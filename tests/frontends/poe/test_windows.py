"""POE windows: the paper's averaging and the improved chained line fit."""

import itertools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vtloc.frontends.core.measurements import Heading
from vtloc.frontends.core.poses import look_at
from vtloc.frontends.poe.windows import WindowFrame, average_headings, improved_line, split_windows
from vtloc.sim.standins.poe_flow import PlanarScene

K = np.array([[457.0, 0.0, 319.5], [0.0, 457.0, 239.5], [0.0, 0.0, 1.0]])


def test_split_windows_is_non_overlapping_by_travel():
    travel = np.arange(0, 0.1001, 0.0033)
    wins = split_windows(travel, 0.01)
    assert wins[0] == (0, 4)                                  # 4 × 3.3 mm ≥ 1 cm
    assert all(b == a2 for (_, b), (a2, _) in itertools.pairwise(wins))
    assert all(travel[b] - travel[a] >= 0.01 - 1e-9 for a, b in wins)
    with pytest.raises(ValueError, match="window_m"):
        split_windows(travel, 0.0)


def test_average_headings_skips_invalid_and_reports_none_valid():
    hs = [Heading(0, 1, "c", [10.0, 20.0], np.eye(2), True, "paper"),
          Heading.invalid(1, 2, "c", "paper", "no motion"),
          Heading(2, 3, "c", [14.0, 24.0], np.eye(2), True, "paper")]
    h = average_headings(hs)
    assert h.valid and np.allclose(h.poe_px, [12.0, 22.0]) and (h.stamp0_ns, h.stamp1_ns) == (0, 3)
    bad = average_headings([hs[1]])
    assert not bad.valid and "no motion" in bad.reason


@pytest.mark.parametrize("length_m, stride", [(0.012, 1), (0.15, 5)])
def test_improved_window_recovers_the_heading(length_m, stride):
    """A descent from 0.5 m with 0.3° rotation jitter; the 15 cm window spans a 1.4× scale change."""
    scene = PlanarScene.seeded(3, size_px=2048, extent_m=1.5)
    rng = np.random.default_rng(2)
    base = look_at([0.0, 0.0, 0.5], [0.0, 0.0, 0.0], up=(0, 1, 0))
    heading_world = np.array([0.04, -0.03, -1.0]) / np.linalg.norm([0.04, -0.03, -1.0])
    n = round(length_m / 0.0033) + 1
    frames, poses = [], []
    for i in range(n):
        T = base.copy()
        T[:3, 3] = base[:3, 3] + heading_world * 0.0033 * i
        T[:3, :3] = base[:3, :3] @ Rotation.from_rotvec(rng.normal(0, np.radians(0.3), 3)).as_matrix()
        poses.append(T)
        frames.append(WindowFrame(scene.render(K, T, 640, 480), i, 0.0033 * i, float(T[2, 3]),
                                  base[:3, :3].T @ np.array([0.0, 0.0, 1.0])))
    line = improved_line(frames, K, "rgbd", stride=stride)
    assert line.heading.valid, line.heading.reason
    d = poses[0][:3, :3].T @ heading_world                  # the true heading in the true first frame
    truth = (K @ d)[:2] / (K @ d)[2]
    # seed 2 measured 1.0 px (1.2 cm) and 1.65 px (15 cm) with the LK grid, 0.8 px with DIS's dense flow; over
    # four other seeds the 15 cm window erred by 1.9-6 px with either flow, so the bound is not tighter here
    assert np.linalg.norm(line.heading.poe_px - truth) < 2.0, (line.heading.poe_px, truth)
    assert np.linalg.norm(line.offset_m) < 2e-4              # no translation jitter: the path is the line


def test_pivot_line_recovers_the_hand_heading_under_play_about_the_wrist():
    """Play turns the hand about a wrist pivot 17 cm behind the camera: each frame's camera moves by
    rotation × lever (~0.9 mm at 0.3°, against 3.3 mm of travel). Over a 1.3 cm window the camera
    centres' line is then far off the hand's heading; the line through the pivots, placed with each
    frame's measured rotation, is not. Five seeded windows."""
    scene = PlanarScene.seeded(3, size_px=2048, extent_m=1.5)
    base = look_at([0.0, 0.0, 0.5], [0.0, 0.0, 0.0], up=(0, 1, 0))
    heading_world = np.array([0.04, -0.03, -1.0]) / np.linalg.norm([0.04, -0.03, -1.0])
    pivot_cam = np.array([0.06, 0.0, -0.17])                  # camera 6 cm beside, wrist 17 cm behind
    pivot0 = base[:3, 3] + base[:3, :3] @ pivot_cam
    hand_err, camera_err = [], []
    for seed in range(5):
        rng = np.random.default_rng(seed)
        frames, poses = [], []
        for i in range(5):
            T = base.copy()
            T[:3, :3] = base[:3, :3] @ Rotation.from_rotvec(rng.normal(0, np.radians(0.3), 3)).as_matrix()
            T[:3, 3] = pivot0 + heading_world * 0.0033 * i - T[:3, :3] @ pivot_cam
            poses.append(T)
            frames.append(WindowFrame(scene.render(K, T, 640, 480), i, 0.0033 * i, float(T[2, 3]),
                                      base[:3, :3].T @ np.array([0.0, 0.0, 1.0])))
        d = poses[0][:3, :3].T @ heading_world              # the hand's heading in the true first frame
        truth = (K @ d)[:2] / (K @ d)[2]
        hand = improved_line(frames, K, "rgbd", pivot_cam_m=pivot_cam)
        camera = improved_line(frames, K, "rgbd")
        assert hand.heading.valid and camera.heading.valid
        hand_err.append(np.linalg.norm(hand.heading.poe_px - truth))
        camera_err.append(np.linalg.norm(camera.heading.poe_px - truth))
    # measured: hand 1.3-10.3 px (median 2.5), camera 13-94 px (median 41)
    assert np.median(hand_err) < 4.0 and max(hand_err) < 15.0, hand_err
    assert np.median(camera_err) > 15.0, camera_err
    assert all(h < c for h, c in zip(hand_err, camera_err)), (hand_err, camera_err)
