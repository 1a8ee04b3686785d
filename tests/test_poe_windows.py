"""POE windows: the paper's averaging and the improved chained line fit (DESIGN §5.1)."""

import itertools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vtloc.frontends.measurements import Heading
from vtloc.frontends.poe_synthetic import PlanarScene
from vtloc.frontends.poe_windows import WindowFrame, average_headings, improved_line, split_windows
from vtloc.frontends.poses import look_at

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
    assert np.linalg.norm(line.heading.poe_px - truth) < 1.5, (line.heading.poe_px, truth)
    assert np.linalg.norm(line.offset_m) < 2e-4              # no translation jitter: the path is the line
