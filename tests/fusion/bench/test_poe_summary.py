"""The POE bench's figures: pooled spread about each descent's mean, error std, valid fraction."""

import argparse

import numpy as np

from vtloc.fusion.bench import poe as bench_poe
from vtloc.fusion.bench import servo as bench_servo


def test_summary_pools_spread_per_descent_and_counts_invalid():
    rng = np.random.default_rng(0)
    per_descent = []
    for offset in (0.0, 500.0):                 # two descents with very different means
        est = offset + rng.normal(0, [3.0, 1.0], (400, 2))
        truth = est - rng.normal(0, [2.0, 0.5], (400, 2))
        items = [(e, t) for e, t in zip(est, truth)] + [(None, np.zeros(2))] * 100
        per_descent.append({(10.0, "improved"): items})
    (row,) = bench_poe.summarize(per_descent, (10.0,), ("improved",))
    assert np.allclose(row["std_px"], [3.0, 1.0], rtol=0.1)           # the 500 px offset does not count
    assert np.allclose(row["error_std_px"], [2.0, 0.5], rtol=0.1)
    assert row["valid_fraction"] == 0.8 and row["windows"] == 1000
    assert row["paper_std_px"] == [19, 27]


def test_bench_arguments_parse_with_choices():
    p = argparse.ArgumentParser()
    bench_servo.add_arguments(p)
    args = p.parse_args(["--estimator", "poe", "--method", "improved", "--trials", "3"])
    assert args.estimator == "poe" and args.trials == 3
    p = argparse.ArgumentParser()
    bench_poe.add_arguments(p)
    assert p.parse_args([]).trials == 2


def test_sim_world_renders_one_camera_of_a_rig_with_calibration_uncertainty():
    """The one-camera rig keeps only that camera's calibration uncertainty (the rig refuses the others)."""
    from types import SimpleNamespace

    from vtloc.frontends.core.rig import load_rig
    from vtloc.sim.world.scenario import load_scenario

    rig = load_rig()
    assert set(rig.calibration_uncertainty.cameras) - {"rgbd"}       # the default rig names other cameras
    world = bench_poe.make_world(SimpleNamespace(world="sim", camera="rgbd", object=None), 0, load_scenario("paper"),
                                 rig)
    try:
        assert [c.name for c in world.rig.cameras] == ["rgbd"]
    finally:
        world.close()
