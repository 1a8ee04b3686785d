"""Configs load strictly: unknown keys, wrong types and impossible values name the file and the key."""

import textwrap

import pytest

from vtloc.frontends.core import typed_config
from vtloc.frontends.core.errors import ConfigError, VtlocError
from vtloc.frontends.core.rig import RigConfig, load_rig


def _write(tmp_path, text, name="rig.yaml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


GOOD = """
name: test
cameras:
  - name: cam
    width: 64
    height: 48
    fx: 50.0
    fy: 50.0
    cx: 31.5
    cy: 23.5
    hand_T_cam: {translation_m: [0.06, 0, 0], rpy_deg: [0, 0, 0]}
"""


def test_paper_rig_loads_with_the_papers_numbers():
    rig = load_rig("ur5e_collocated")
    assert abs(rig.camera("rgbd").hfov_deg - 70.0) < 0.1
    assert abs(rig.camera("wide").hfov_deg - 100.0) < 0.1
    assert rig.camera("rgbd").has_depth and not rig.camera("wide").has_depth
    # the cameras sit 6 cm to either side of the GelSight
    assert abs(rig.hand_T_cam_matrix("rgbd")[0, 3] - 0.06) < 1e-12
    assert abs(rig.hand_T_cam_matrix("wide")[0, 3] + 0.06) < 1e-12
    assert rig.gelsight.pixmm == pytest.approx(0.0295)
    w_mm, h_mm = rig.gelsight.field_mm
    assert w_mm == pytest.approx(18.9, abs=0.05) and h_mm == pytest.approx(14.2, abs=0.05)


def test_good_config_loads(tmp_path):
    rig = typed_config.load_yaml(RigConfig, _write(tmp_path, GOOD))
    assert rig.camera("cam").K[0, 0] == 50.0


def test_unknown_key_names_file_and_key(tmp_path):
    p = _write(tmp_path, GOOD + "    focal_typo: 3\n")
    with pytest.raises(ConfigError) as exc:
        typed_config.load_yaml(RigConfig, p)
    assert str(p) in str(exc.value) and "cameras[0].focal_typo" in str(exc.value)


def test_unknown_top_level_key(tmp_path):
    p = _write(tmp_path, GOOD + "colour: red\n")
    with pytest.raises(ConfigError, match=r"unknown key colour"):
        typed_config.load_yaml(RigConfig, p)


def test_wrong_type_names_key(tmp_path):
    p = _write(tmp_path, GOOD.replace("width: 64", "width: wide"))
    with pytest.raises(ConfigError) as exc:
        typed_config.load_yaml(RigConfig, p)
    assert str(p) in str(exc.value) and "cameras[0].width" in str(exc.value)


def test_negative_focal_length_names_key(tmp_path):
    p = _write(tmp_path, GOOD.replace("fx: 50.0", "fx: -50.0"))
    with pytest.raises(ConfigError) as exc:
        typed_config.load_yaml(RigConfig, p)
    assert str(p) in str(exc.value) and "fx" in str(exc.value) and "positive" in str(exc.value)


def test_wrong_tuple_length(tmp_path):
    p = _write(tmp_path, GOOD.replace("translation_m: [0.06, 0, 0]", "translation_m: [0.06, 0]"))
    with pytest.raises(ConfigError, match="translation_m"):
        typed_config.load_yaml(RigConfig, p)


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        typed_config.load_yaml(RigConfig, tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="not valid YAML"):
        typed_config.load_yaml(RigConfig, _write(tmp_path, "a: [1, 2"))


def test_unknown_config_name_lists_known():
    with pytest.raises(ConfigError, match="ur5e_collocated"):
        load_rig("no_such_rig")


def test_config_errors_are_vtloc_errors():
    assert issubclass(ConfigError, VtlocError)


def test_round_trip_through_dict(tmp_path):
    rig = typed_config.load_yaml(RigConfig, _write(tmp_path, GOOD))
    again = typed_config.from_dict(RigConfig, typed_config.to_dict(rig))
    assert again == rig
