"""Config fuzzing: every number of the rig, object, scenario, estimator and session configs is checked at
load. Each numeric field made NaN, +inf or -inf is refused, naming the file, the key path (once) and the
value; each field whose sign is physical is refused negative; random values never get past the loader as
anything but a config or a ``ConfigError``."""

from __future__ import annotations

import copy
import math
import types

import numpy as np
import pytest
import trimesh
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vtloc.frontends.core import typed_config
from vtloc.frontends.core.errors import ConfigError, SafetyError
from vtloc.frontends.core.rig import RigConfig, SafetyConfig, load_rig
from vtloc.frontends.objects.model import ObjectConfig, load_object_config
from vtloc.fusion.estimator.config import EstimatorConfig, load_estimator_config
from vtloc.fusion.robot.safety import check_target
from vtloc.fusion.session.profile import load_session_profile
from vtloc.sim.world.scenario import ScenarioConfig, load_scenario

pytestmark = pytest.mark.reliability

BAD = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


def numeric_leaves(tree, path: str = "") -> list[str]:
    """Dotted key paths (``cameras[0].hand_T_cam.translation_m[1]``) of every number in a config tree."""
    out = []
    if isinstance(tree, dict):
        for k, v in tree.items():
            out += numeric_leaves(v, f"{path}.{k}" if path else str(k))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            out += numeric_leaves(v, f"{path}[{i}]")
    elif isinstance(tree, (int, float)) and not isinstance(tree, bool):
        out.append(path)
    return out


def _steps(path: str) -> list:
    steps = []
    for part in path.split("."):
        name, *indices = part.replace("]", "").split("[")
        steps.append(name)
        steps += [int(i) for i in indices]
    return steps


def get(tree, path: str):
    for step in _steps(path):
        tree = tree[step]
    return tree


def with_value(tree, path: str, value):
    out = copy.deepcopy(tree)
    *head, last = _steps(path)
    node = out
    for step in head:
        node = node[step]
    node[last] = value
    return out


RIG = typed_config.to_dict(load_rig())
RIG_LEAVES = numeric_leaves(RIG)
# Fields whose negative values mean something (a mount offset, an angle, a distortion coefficient, a box
# corner, a clock offset); every other number of the rig is refused negative.
SIGNED = ("translation_m", "rpy_deg", "distortion", "workspace_min_m", "latency_ms")


def _signed(path: str) -> bool:
    return any(f".{name}[" in f".{path}" or f".{name}" == f".{path}"[-len(name) - 1:] for name in SIGNED)


def _load(tmp_path, data, name: str = "rig.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def _assert_refusal(exc: ConfigError, source, path: str, value_text: str) -> None:
    text = str(exc)
    assert str(source) in text, text
    assert text.count(path) == 1, (path, text)                  # the key path, once
    assert value_text in text.split(path, 1)[1], (value_text, text)
    assert "np.float" not in text, text


def test_the_rig_has_the_numbers_this_test_expects():
    assert len(RIG_LEAVES) > 60 and "safety.table_z_m" in RIG_LEAVES and "cameras[0].fx" in RIG_LEAVES
    assert "gelsight.hand_T_gel.translation_m[2]" in RIG_LEAVES
    assert "calibration_uncertainty.cameras.rgbd.latency_sigma_ms" in RIG_LEAVES


@pytest.mark.parametrize("leaf", RIG_LEAVES)
def test_every_rig_number_made_nan_or_infinite_is_refused(leaf, tmp_path):
    for text, value in BAD.items():
        source = _load(tmp_path, with_value(RIG, leaf, value))
        with pytest.raises(ConfigError) as exc:
            load_rig(source)
        _assert_refusal(exc.value, source, leaf, text)


@pytest.mark.parametrize("leaf", [leaf for leaf in RIG_LEAVES if not _signed(leaf)])
def test_every_unsigned_rig_number_made_negative_is_refused(leaf, tmp_path):
    value = get(RIG, leaf)
    negative = -abs(value) - 1 if isinstance(value, int) else -abs(value) - 0.5
    source = _load(tmp_path, with_value(RIG, leaf, negative))
    with pytest.raises(ConfigError) as exc:
        load_rig(source)
    assert str(source) in str(exc.value) and leaf.rsplit(".", 1)[-1].split("[")[0] in str(exc.value)


@pytest.mark.parametrize("leaf", [leaf for leaf in RIG_LEAVES if _signed(leaf)])
def test_signed_rig_numbers_may_be_slightly_negative(leaf, tmp_path):
    load_rig(_load(tmp_path, with_value(RIG, leaf, get(RIG, leaf) - 0.01)))


@pytest.mark.parametrize("block, why", [
    ({"workspace_min_m": [-0.8, -0.8, 0.5], "workspace_max_m": [0.8, 0.8, 0.5]}, "positive volume"),
    ({"table_z_m": 2.0}, "table_z_m"),
    ({"table_z_m": -0.1}, "table_z_m"),
    ({"min_table_clearance_m": 1.5}, "min_table_clearance_m"),
    ({"max_speed_mps": 0.0}, "max_speed_mps"),
    ({"max_speed_mps": 25.0}, "max_speed_mps"),
    ({"max_accel_mps2": 0.0}, "max_accel_mps2"),
    ({"contact_force_n": 0.0}, "contact_force_n"),
    ({"contact_force_n": 1500.0}, "contact_force_n"),
])
def test_the_safety_block_is_checked_hardest(block, why, tmp_path):
    data = copy.deepcopy(RIG)
    data["safety"].update(block)
    source = _load(tmp_path, data)
    with pytest.raises(ConfigError, match=why):
        load_rig(source)


def test_a_nan_table_height_cannot_switch_the_clearance_check_off():
    """The rig refuses it at load; and should limits ever hold a NaN, every target is refused, never waved
    through (a NaN compares false with everything)."""
    with pytest.raises(ValueError, match="table_z_m"):
        SafetyConfig(table_z_m=math.nan)
    nan_limits = types.SimpleNamespace(workspace_min_m=(-0.8, -0.8, 0.0), workspace_max_m=(0.8, 0.8, 1.4),
                                       table_z_m=math.nan, min_table_clearance_m=0.01)
    target = np.eye(4)
    target[:3, 3] = (0.4, 0.0, 0.0)
    with pytest.raises(SafetyError, match="not finite"):
        check_target(target, nan_limits)
    with pytest.raises(SafetyError, match="below the table clearance"):
        check_target(target, SafetyConfig(min_table_clearance_m=0.01))


def test_a_missing_gelsight_calibration_file_is_refused_at_load(tmp_path):
    data = copy.deepcopy(RIG)
    data["gelsight"]["calibration"] = str(tmp_path / "absent.npz")
    source = _load(tmp_path, data)
    with pytest.raises(ConfigError, match=r"gelsight\.calibration.*absent\.npz"):
        load_rig(source)
    assert typed_config.from_dict(RigConfig, data).gelsight.calibration.endswith("absent.npz")  # from a log: kept


VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10 ** 20, 10 ** 20),
                   st.text(max_size=4), st.none(), st.booleans(), st.lists(st.floats(), max_size=3),
                   st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


@settings(max_examples=300, derandomize=True, deadline=None, suppress_health_check=list(HealthCheck))
@given(leaf=st.sampled_from(RIG_LEAVES), value=VALUES)
def test_random_rig_values_load_or_are_refused_cleanly(leaf, value):
    try:
        rig = typed_config.from_dict(RigConfig, with_value(RIG, leaf, value), "fuzzed rig")
    except ConfigError as exc:
        assert str(exc).startswith("fuzzed rig: ") and "np.float" not in str(exc)
        return
    assert not (isinstance(value, float) and not math.isfinite(value)), (leaf, value)
    s = rig.safety                               # what loads keeps the safety block sound
    assert all(lo < hi for lo, hi in zip(s.workspace_min_m, s.workspace_max_m))
    assert s.workspace_min_m[2] <= s.table_z_m <= s.workspace_max_m[2] and 0 < s.max_speed_mps <= 2.0


# ------------------------------------------------------------------------------- the other configs
def _configs():
    out = [("objects", name, ObjectConfig, load_object_config)
           for name in ("box_cutter", "circuit_board", "folding_knife", "glue_gun", "m6_bolt", "metal_pin")]
    out += [("scenarios", name, ScenarioConfig, load_scenario) for name in ("ideal", "paper")]
    out.append(("estimator", "default", EstimatorConfig, load_estimator_config))
    return out


@pytest.mark.parametrize("kind, name, cls, load", _configs(), ids=[f"{c[0]}/{c[1]}" for c in _configs()])
def test_every_number_of_the_shipped_configs_made_nan_or_infinite_is_refused(kind, name, cls, load, tmp_path):
    data = yaml.safe_load(typed_config.resolve_config(kind, name).read_text())
    leaves = numeric_leaves(data)
    assert leaves
    for leaf in leaves:
        for text, value in BAD.items():
            source = _load(tmp_path, with_value(data, leaf, value), f"{name}.yaml")
            with pytest.raises(ConfigError) as exc:
                load(source)
            _assert_refusal(exc.value, source, leaf, text)


@pytest.mark.parametrize("profile", ["demo", "online", "replay"])
def test_session_profiles_check_their_estimator_overrides_and_pipeline_at_load(profile, tmp_path):
    data = yaml.safe_load(typed_config.resolve_config("session", profile).read_text())
    for section, key in (("estimator", "play_deg"), ("pipeline", "heading_every_m")):
        for text, value in {**BAD, "-1": -1.0}.items():
            changed = copy.deepcopy(data)
            changed.setdefault(section, {})[key] = value
            source = _load(tmp_path, changed, f"{profile}.yaml")
            with pytest.raises(ConfigError) as exc:
                load_session_profile(source)
            _assert_refusal(exc.value, source, f"{section}.{key}", text)


def test_objects_refuse_contact_points_off_the_object_and_infinite_periods(tmp_path):
    data = yaml.safe_load(typed_config.resolve_config("objects", "box_cutter").read_text())
    far = copy.deepcopy(data)
    for point, why in (([5.0, 0.0, 0.0], "must be in"), ([0.5, 0.0, 0.0], "not on the object")):
        far["contacts"][0]["point_m"] = point           # 5 m, and 0.5 m, from a 13 cm object
        with pytest.raises(ConfigError, match=rf"contacts\.{far['contacts'][0]['name']}\.point_m.*{why}"):
            load_object_config(_load(tmp_path, far, "far.yaml"))
    far = copy.deepcopy(data)
    far["contact_point_m"] = [0.0, 0.0, 5.0]
    with pytest.raises(ConfigError, match="contact_point_m"):
        load_object_config(_load(tmp_path, far, "far2.yaml"))
    periodic = next(i for i, c in enumerate(data["contacts"]) if c.get("period_mm"))
    inf = with_value(data, f"contacts[{periodic}].period_mm", math.inf)
    with pytest.raises(ConfigError, match="period_mm"):
        load_object_config(_load(tmp_path, inf, "inf.yaml"))


def test_a_nested_key_is_named_once_and_numbers_plainly(tmp_path):
    data = yaml.safe_load(typed_config.resolve_config("scenarios", "paper").read_text())
    data.setdefault("play", {})["play_deg"] = 30.0
    source = _load(tmp_path, data, "paper.yaml")
    with pytest.raises(ConfigError) as exc:
        load_scenario(source)
    assert "play.play_deg" in str(exc.value) and "play.play.play_deg" not in str(exc.value)
    from vtloc.frontends.objects.library import _check_bbox  # the message that showed np.float64(130.0)

    cfg = load_object_config("box_cutter")
    with pytest.raises(ConfigError) as exc:
        _check_bbox(cfg, trimesh.creation.box((0.5, 0.5, 0.5)))
    assert "np.float" not in str(exc.value) and "0.13" in str(exc.value)
