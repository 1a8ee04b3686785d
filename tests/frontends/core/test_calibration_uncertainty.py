"""The rig's calibration_uncertainty block: defaults for an uncalibrated cell, and bad values refused by key."""

import pytest
import yaml

from vtloc.frontends.core import typed_config
from vtloc.frontends.core.calibration_uncertainty import CameraUncertainty
from vtloc.frontends.core.errors import ConfigError
from vtloc.frontends.core.rig import load_rig


def _write(tmp_path, data) -> str:
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_the_shipped_rig_carries_the_typical_errors_of_an_uncalibrated_cell(rig):
    unc = rig.calibration_uncertainty
    rgbd = unc.camera("rgbd")
    assert rgbd.latency_ms == 0.0 and rgbd.latency_sigma_ms == 70.0
    assert (rgbd.hand_T_cam_sigma_mm, rgbd.hand_T_cam_sigma_deg) == (2.0, 0.6)
    assert unc.gelsight.hand_T_gel_sigma_mm == 0.5 and unc.gelsight.hand_T_gel_sigma_deg == 0.3
    assert unc.camera("no such camera") == CameraUncertainty()   # a camera left out gets the defaults


@pytest.mark.parametrize("key", ["latency_sigma_ms", "hand_T_cam_sigma_mm", "focal_sigma_rel"])
@pytest.mark.parametrize("value", [float("nan"), float("inf"), -1.0])
def test_a_non_finite_or_negative_sigma_is_refused_naming_the_key(tmp_path, rig, key, value):
    data = typed_config.to_dict(rig)
    data["calibration_uncertainty"]["cameras"]["rgbd"][key] = value
    with pytest.raises(ConfigError, match=rf"calibration_uncertainty\.cameras\.rgbd\.{key}"):
        load_rig(_write(tmp_path, data))


def test_a_latency_may_be_negative_but_not_infinite(tmp_path, rig):
    data = typed_config.to_dict(rig)
    data["calibration_uncertainty"]["gelsight"]["latency_ms"] = -5.0      # stamps that run early
    assert load_rig(_write(tmp_path, data)).calibration_uncertainty.gelsight.latency_ms == -5.0
    data["calibration_uncertainty"]["gelsight"]["latency_ms"] = float("inf")
    with pytest.raises(ConfigError, match=r"calibration_uncertainty\.gelsight\.latency_ms"):
        load_rig(_write(tmp_path, data))


def test_unknown_keys_and_cameras_are_refused_by_name(tmp_path, rig):
    data = typed_config.to_dict(rig)
    data["calibration_uncertainty"]["cameras"]["rgbd"]["latncy_ms"] = 40.0
    with pytest.raises(ConfigError, match=r"unknown key calibration_uncertainty\.cameras\.rgbd\.latncy_ms"):
        load_rig(_write(tmp_path, data))
    data = typed_config.to_dict(rig)
    data["calibration_uncertainty"]["cameras"]["thermal"] = {"latency_ms": 10.0}
    with pytest.raises(ConfigError, match=r"calibration_uncertainty\.cameras\.thermal: no such camera"):
        load_rig(_write(tmp_path, data))
