"""``vtloc bench accuracy --workers 2`` on a local Ray of 2 CPUs: every trial as in the serial run, and an
interrupted run resumed to the same JSON. Two short approaches (30 cm, 10 waypoints) keep it to a minute."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from vtloc.frontends.core import typed_config
from vtloc.fusion.cli.main import main

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def short_scenario(tmp_path_factory) -> Path:
    data = yaml.safe_load(Path(typed_config.resolve_config("scenarios", "paper")).read_text())
    data.update(name="short", start_height_m=0.3, waypoints=10)
    path = tmp_path_factory.mktemp("scenario") / "short.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def without_run(doc: dict) -> dict:
    return {**doc, "sweep": {k: v for k, v in doc["sweep"].items() if k != "run"}}


def test_workers_give_the_serial_trials_and_resume_gives_the_same_json(short_scenario, tmp_path, capsys):
    pytest.importorskip("ray", reason="Ray is the cluster extra: pip install -e '.[cluster]' (CI installs it)")
    base = ["bench", "accuracy", "--scenario", str(short_scenario), "--repeats", "2"]
    assert main([*base, "--json", str(tmp_path / "serial.json")]) == 0
    assert main([*base, "--workers", "2", "--json", str(tmp_path / "ray.json")]) == 0
    serial = json.loads((tmp_path / "serial.json").read_text())
    on_ray = json.loads((tmp_path / "ray.json").read_text())
    assert serial["sweep"]["run"]["backend"] == "serial" and on_ray["sweep"]["run"]["backend"] == "ray"
    assert len(serial["trials"]) == 2 and not serial["failures"]
    assert on_ray["trials"] == serial["trials"]                  # trial by trial, to the last digit
    assert without_run(on_ray) == without_run(serial)

    # as a run killed after its first trial leaves the file (the stream rewrites it after each trial)
    cut = dict(serial, sweep={**serial["sweep"], "complete": False, "finished": 1,
                              "outcomes": serial["sweep"]["outcomes"][:1]})
    for key in ("vision", "sequential", "fused", "trials"):
        cut.pop(key)
    (tmp_path / "cut.json").write_text(json.dumps(cut))
    assert main([*base, "--resume", "--json", str(tmp_path / "cut.json")]) == 0
    resumed = json.loads((tmp_path / "cut.json").read_text())
    assert resumed["sweep"]["run"]["resumed"] == 1
    assert without_run(resumed) == without_run(serial)
    assert "2 trials (1 resumed)" in capsys.readouterr().out
