"""The vtloc command line: --help everywhere, exit codes, and ``vtloc inspect`` (text and --json)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from vtloc.fusion.cli import main as cli
from vtloc.fusion.cli.inspect import inspect_log
from vtloc.fusion.log import topics


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    try:
        code = cli.main(list(argv))
    except SystemExit as exc:          # argparse exits for --help and usage errors
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("argv", [["--help"], ["bench", "--help"]]
                         + [[name, "--help"] for name in cli.COMMANDS]
                         + [["bench", name, "--help"] for name in cli.BENCHES])
def test_help_exits_zero_everywhere(capsys, argv):
    code, out, _err = run_cli(capsys, *argv)
    assert code == 0 and "usage: vtloc" in out


def test_usage_errors_exit_two_and_vtloc_errors_exit_one(capsys, tmp_path):
    assert run_cli(capsys)[0] == 2                                  # no command
    assert run_cli(capsys, "no-such-command")[0] == 2
    assert run_cli(capsys, "inspect")[0] == 2                       # nothing to inspect
    code, _out, err = run_cli(capsys, "inspect", str(tmp_path / "absent.mcap"))
    assert code == 1
    lines = err.strip().splitlines()
    assert lines == [lines[0]] and lines[0].startswith("vtloc: error: ") and "absent.mcap" in lines[0]
    code, _out, err = run_cli(capsys, "-v", "inspect", str(tmp_path / "absent.mcap"))
    assert code == 1 and "caused by FileNotFoundError" in err and "Traceback" not in err   # -v: the causes
    code, _out, err = run_cli(capsys, "-vv", "inspect", str(tmp_path / "absent.mcap"))
    assert code == 1 and "Traceback" in err                         # -vv shows where it failed


def test_bench_lists_what_is_registered(capsys):
    code, out, _err = run_cli(capsys, "bench")
    assert code == 0
    for name in cli.BENCHES:
        assert name in out


def test_inspect_reports_topics_counts_rig_and_json(capsys, tmp_path, log_kit):
    rig = log_kit.tiny_rig()
    records = log_kit.make_records(rig, 3)
    path = log_kit.write_log(tmp_path / "log.mcap", records, rig=rig)
    code, out, _err = run_cli(capsys, "inspect", str(path))
    assert code == 0
    assert "/cam/rgbd/color | foxglove.CompressedImage | protobuf | 3" in out
    assert f"rig: {rig.name}" in out and "problems: none" in out
    code, out, _err = run_cli(capsys, "inspect", str(path), "--json", "-")
    assert code == 0
    report = json.loads(out)                                       # stdout holds only the JSON
    counts = {t["topic"]: t["messages"] for t in report["topics"]}
    assert counts[topics.ROBOT_STATE] == 3 and counts[topics.camera_depth("rgbd")] == 3
    assert report["records"] == {"CameraFrame": 6, "GelSightFrame": 3, "GelSightTruth": 3,
                                 "GroundTruth": 3, "RobotState": 3}
    assert report["complete"] and report["problems"] == [] and report["rig"]["name"] == rig.name
    assert report["time_range_ns"] == [records[0].stamp_ns, records[-1].stamp_ns]
    json_path = tmp_path / "out" / "report.json"
    assert run_cli(capsys, "inspect", str(path), "--json", str(json_path))[0] == 0
    assert json.loads(json_path.read_text())["messages"] == report["messages"]


def test_inspect_names_the_problems_of_a_damaged_log(capsys, tmp_path, log_kit):
    rig = log_kit.tiny_rig()
    path = log_kit.write_log(tmp_path / "log.mcap", log_kit.make_records(rig, 6), rig=rig, chunk_size=2000)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size * 2 // 3])
    report = inspect_log(cut, require=["/cam/left/color"])
    assert not report["complete"]
    assert any("incomplete" in p for p in report["problems"])
    assert "missing expected topic /cam/left/color" in report["problems"]
    code, out, _err = run_cli(capsys, "inspect", str(cut), "--strict")
    assert code == 1 and "INCOMPLETE" in out


def test_readme_first_command_writes_and_inspects_an_example_log(tmp_path):
    """`vtloc inspect --example OUT.mcap` through the installed entry point, as the README runs it."""
    out = tmp_path / "example.mcap"
    script = Path(sys.executable).parent / "vtloc"
    entry = [str(script)] if script.exists() else [sys.executable, "-m", "vtloc.fusion.cli.main"]
    proc = subprocess.run([*entry, "inspect", "--example", str(out), "--json", "-"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["problems"] == [] and report["rig"]["name"] == "ur5e_collocated"
    assert set(report["records"]) == {"CameraFrame", "GelSightFrame", "GelSightTruth", "GroundTruth",
                                      "LoggedEstimate", "RobotState"}
    assert {topics.ESTIMATE_MESH, topics.estimate_poe("wide"), topics.TF_STATIC} <= set(
        t["topic"] for t in report["topics"])
