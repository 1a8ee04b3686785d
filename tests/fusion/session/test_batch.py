"""``vtloc replay`` on many logs: a folder of three, one of them truncated, replayed into --out-dir with a
summary; a log that cannot be read is a failure with its cause; a resumed batch redoes nothing."""

from __future__ import annotations

import json
import shutil

import pytest

from vtloc.fusion.cli.main import main
from vtloc.fusion.session.batch import find_logs, output_paths, summarize
from vtloc.fusion.session.fused import FusedOptions, SimTrial, run_fused_session
from vtloc.fusion.session.profile import load_session_profile

SHORT = {"start_height_m": 0.3, "waypoints": 10, "hand_speed_mps": 0.2}


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """A folder of three logs of one short approach: two whole, one cut at 60 % of its bytes."""
    folder = tmp_path_factory.mktemp("logs")
    options = FusedOptions.from_profile(load_session_profile("demo"), servo=False, touch=False, color_encoding="raw")
    run_fused_session(SimTrial("box_cutter", "ideal", seed=0, scenario_overrides=SHORT), options,
                      out=folder / "a.mcap")
    shutil.copy(folder / "a.mcap", folder / "b.mcap")
    data = (folder / "a.mcap").read_bytes()
    (folder / "c.mcap").write_bytes(data[: int(0.6 * len(data))])
    return folder


def without_run(doc: dict) -> dict:
    return {**doc, "sweep": {k: v for k, v in doc["sweep"].items() if k != "run"}}


def test_a_folder_of_three_logs_one_truncated_is_replayed_and_summarized(logs, tmp_path, capsys):
    out, doc_path = tmp_path / "out", tmp_path / "batch.json"
    assert main(["replay", str(logs), "--out-dir", str(out), "--modes", "vision,fused", "--json", str(doc_path)]) == 0
    printed = capsys.readouterr().out
    doc = json.loads(doc_path.read_text())
    s = doc["summary"]
    assert s["logs"] == 3 and s["replayed"] == 3 and s["failed"] == 0
    assert set(s["modes"]) == {"vision", "fused"} and s["modes"]["fused"]["logs"] == 3
    fused = s["modes"]["fused"]
    assert fused["median_trans_mm"] <= fused["p95_trans_mm"] <= fused["worst_trans_mm"] < 5.0
    truncated = [k for k, found in s["problems"].items() if any("incomplete" in p for p in found)]
    assert [k.rsplit("/", 1)[-1] for k in truncated] == ["c.mcap"]       # the cut log, with the reader's cause
    assert "incomplete" in printed and "| fused |" in printed
    for name in ("a", "b", "c"):
        assert (out / f"{name}.replay.mcap").stat().st_size > 0 and (out / f"{name}.replay.json").exists()
    # resumed: every log is already done, nothing is replayed again and the document is the same
    (out / "a.replay.mcap").unlink()
    assert main(["replay", str(logs), "--out-dir", str(out), "--modes", "vision,fused", "--json", str(doc_path),
                 "--resume"]) == 0
    again = json.loads(doc_path.read_text())
    assert again["sweep"]["run"]["resumed"] == 3 and not (out / "a.replay.mcap").exists()
    assert without_run(again) == without_run(doc)


def test_a_log_that_cannot_be_read_is_reported_by_cause_and_the_others_go_on(logs, tmp_path, capsys):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not a log at all")
    out = tmp_path / "out"
    assert main(["replay", str(logs / "a.mcap"), str(junk), str(tmp_path / "missing.mcap"), "--out-dir", str(out),
                 "--modes", "fused", "--json", str(tmp_path / "b.json")]) == 0
    s = json.loads((tmp_path / "b.json").read_text())["summary"]
    assert s["replayed"] == 1 and s["failed"] == 2
    failed = {e["log"]: e["cause"] for entries in s["failures_by_cause"].values() for e in entries}
    assert set(failed) == {str(junk), str(tmp_path / "missing.mcap")}
    assert all(cause for cause in failed.values())
    assert "failed (" in capsys.readouterr().out


def test_on_ray_the_batch_gives_the_serial_results(logs, tmp_path):
    pytest.importorskip("ray", reason="Ray is the cluster extra: pip install -e '.[cluster]' (CI installs it)")
    docs = []
    for workers in ("1", "2"):
        path = tmp_path / f"w{workers}.json"
        assert main(["replay", str(logs / "a.mcap"), str(logs / "c.mcap"), "--out-dir", str(tmp_path / workers),
                     "--modes", "fused", "--workers", workers, "--json", str(path)]) == 0
        docs.append(json.loads(path.read_text()))
    strip = [[{k: v for k, v in r.items() if k != "out"} for r in d["logs"]] for d in docs]
    assert strip[0] == strip[1] and docs[1]["sweep"]["run"]["backend"] == "ray"


def test_names_and_the_summary_of_no_truth(tmp_path):
    (tmp_path / "x").mkdir()
    for name in ("x/run.mcap", "run.mcap", "notes.txt"):
        (tmp_path / name).write_bytes(b"")
    logs = find_logs([tmp_path / "x", tmp_path / "run.mcap", tmp_path / "x" / "run.mcap"])
    assert logs == [tmp_path / "x" / "run.mcap", tmp_path / "run.mcap"]
    assert [p.name for p in output_paths(logs, tmp_path)] == ["run.replay.mcap", "run-2.replay.mcap"]
    s = summarize([{"log": "l", "errors": {}, "problems": []}], [{"log": "m", "cause": "LogError: bad"}])
    assert s["modes"] == {} and s["without_truth"] == 1 and s["failures_by_cause"] == {
        "LogError": [{"log": "m", "cause": "LogError: bad"}]}
