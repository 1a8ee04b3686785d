"""Scenario configs: the shipped ones load, bad ones fail with ConfigError before anything renders."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from vtloc.frontends.core.errors import ConfigError, VtlocError
from vtloc.frontends.core.rig import load_rig
from vtloc.frontends.core.typed_config import from_dict
from vtloc.frontends.objects.model import ObjectConfig
from vtloc.sim.world import world as world_mod
from vtloc.sim.world.scenario import ScenarioConfig, draw_goal_error, load_scenario
from vtloc.sim.world.world import SimWorld


def write_scenario(tmp_path, base: str = "paper", **changes) -> str:
    data = yaml.safe_load(open(load_scenario_path(base)).read())
    for key, value in changes.items():
        node = data
        parts = key.split(".")
        for part in parts[:-1]:
            node = node[part]
        node[parts[-1]] = value
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def load_scenario_path(name: str):
    from vtloc.frontends.core.typed_config import resolve_config

    return resolve_config("scenarios", name)


def test_shipped_scenarios_load():
    paper = load_scenario("paper")
    ideal = load_scenario("ideal")
    assert paper.waypoints == 100 and paper.start_height_m == pytest.approx(1.0)
    assert paper.play.play_deg > 0 and 0.15 <= paper.play.lever_m <= 0.2
    assert paper.goal_error.random_max_m == pytest.approx(0.10)
    assert 0.5 <= paper.touch.press_depth_mm <= 1.5
    assert ideal.play.play_deg == 0 and ideal.play.drift_deg == 0
    assert ideal.camera_noise.rgb_noise_dn == 0 and ideal.camera_noise.depth_noise_scale == 0
    assert ideal.goal_error.max_abs_m == (0.0, 0.0)


def test_paper_play_value_carries_its_calibration_table():
    # The play magnitude is calibrated against the paper's POE table; the table obtained sits beside it.
    lines = open(load_scenario_path("paper")).read().splitlines()
    line = next(i for i, s in enumerate(lines) if s.strip().startswith("play_deg:"))
    comment = "\n".join(lines[max(0, line - 12): line])
    assert "(19, 27)" in comment and "10 cm" in comment and "calibrated" in comment.lower()


@pytest.mark.parametrize(("key", "value", "message"), [
    ("placement", {"x_m": 2.6, "y_m": 0.0, "yaw_deg": 0.0}, "off the table"),
    ("goal_error", {"fixed_m": [0.0, 0.0], "random_max_m": 0.2}, "exceeds"),
    ("table.size_m", [0.3, 0.3], "off the table"),
    ("touch.press_depth_mm", 3.0, "press_depth_mm"),
    ("play.play_deg", -0.1, "play_deg"),
    ("surprise", 1, "unknown key surprise"),
])
def test_bad_scenario_fails_at_load(tmp_path, key, value, message):
    path = write_scenario(tmp_path, **{key: value})
    with pytest.raises(ConfigError, match=message) as info:
        load_scenario(path)
    assert "scenario.yaml" in str(info.value)


def test_goal_near_table_edge_names_the_goal():
    # The placement is on the table, but a 10 cm goal error can take the goal over the edge.
    with pytest.raises(ConfigError, match=r"goal_error: .*off the table"):
        from_dict(ScenarioConfig, {"name": "edge", "placement": {"x_m": 0.5, "y_m": 1.95},
                                   "goal_error": {"random_max_m": 0.1}})
    from_dict(ScenarioConfig, {"name": "edge", "placement": {"x_m": 0.5, "y_m": 1.85},
                               "goal_error": {"random_max_m": 0.1}})


def test_unknown_scenario_lists_known():
    with pytest.raises(ConfigError, match=r"known: .*ideal.*paper"):
        load_scenario("nope")


def test_world_rejects_object_off_table_before_rendering(monkeypatch, box_object):
    def no_render(*_a, **_k):
        raise AssertionError("a camera was built although the scenario is invalid")

    monkeypatch.setattr(world_mod, "CameraSynth", no_render)
    monkeypatch.setattr(world_mod, "table_texture", no_render)
    scen = load_scenario("ideal").with_overrides(placement__x_m=2.45)   # centre on, footprint off
    with pytest.raises(ConfigError, match="footprint"):
        SimWorld(scen, load_rig(), box_object(size=(0.12, 0.04, 0.02)), seed=0)
    # A contact point far from the mesh origin can put the goal off the table on its own.
    obj = box_object(size=(0.3, 0.04, 0.02))
    obj.config = ObjectConfig(name="long", source="test", bbox_m=(0.3, 0.04, 0.02), contact_point_m=(0.14, 0, 0.02))
    scen = load_scenario("ideal").with_overrides(placement__x_m=2.4)
    with pytest.raises(ConfigError, match="contact point"):
        SimWorld(scen, load_rig(), obj, seed=0)


def test_with_overrides_revalidates():
    with pytest.raises(ConfigError, match="press_depth_mm"):
        load_scenario("paper").with_overrides(touch__press_depth_mm=0.1)
    assert load_scenario("paper").with_overrides(play__play_deg=0.5).play.play_deg == 0.5


def test_goal_error_draw_is_seeded_and_bounded():
    cfg = load_scenario("paper").goal_error
    a = np.array([draw_goal_error(cfg, np.random.default_rng(s)) for s in range(200)])
    b = np.array([draw_goal_error(cfg, np.random.default_rng(s)) for s in range(200)])
    assert np.array_equal(a, b)
    assert np.abs(a).max() <= 0.10 and np.abs(a).max() > 0.09


def test_world_rejects_unknown_object_before_rendering(monkeypatch, tmp_path):
    def no_render(*_a, **_k):
        raise AssertionError("a camera was built although the object is invalid")

    monkeypatch.setattr(world_mod, "CameraSynth", no_render)
    with pytest.raises(ConfigError, match="unknown object 'no_such_thing'"):
        SimWorld(load_scenario("ideal"), load_rig(), "no_such_thing", seed=0)
    broken = tmp_path / "broken.stl"
    broken.write_text("not a mesh")
    with pytest.raises(VtlocError):
        SimWorld(load_scenario("ideal"), load_rig(), str(broken), seed=0)
