"""Log content is untrusted: damaged session metadata falls back to the profile with one warning, stamps
outside the plausible range are bad messages and problems, and a log finished early says so."""

from __future__ import annotations

import io
import json
import logging

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer

from vtloc.fusion.cli.inspect import inspect_log
from vtloc.fusion.log.reader import LogReader
from vtloc.fusion.log.writer import LogWriter
from vtloc.fusion.session.profile import load_session_profile
from vtloc.fusion.session.replay import settings_from

pytestmark = pytest.mark.reliability


@pytest.mark.parametrize("entry, text", [
    ("estimator_config", '{"play_deg": 0.3, "keyframe_travel_m": 0.00'),      # cut short: not JSON
    ("estimator_config", '{"plax_deg": 0.3}'),                                 # a flipped byte in a key
    ("estimator_config", '{"play_deg": "0.3"}'),
    ("estimator_config", '{"play_deg": NaN}'),
    ("estimator_config", "[1, 2]"),
    ("pipeline_settings", '{"heading_every_m": -0.02}'),
    ("pipeline_settings", '{"touch": "yes"}'),
])
def test_a_bad_session_entry_is_reported_and_the_profile_used(entry, text, caplog):
    profile = load_session_profile("replay")
    problems: list[str] = []
    est, settings = settings_from({"vtloc_session": {entry: text}}, problems)
    assert est == profile.estimator_config() and settings == profile.pipeline
    assert len(problems) == 1 and f"vtloc_session.{entry}" in problems[0]
    with caplog.at_level(logging.WARNING):
        settings_from({"vtloc_session": {entry: text}})           # no list given: one warning instead
    assert caplog.text.count("is invalid") == 1


def test_scenario_play_from_a_damaged_sim_entry_is_ignored():
    problems: list[str] = []
    est, _ = settings_from({"sim": {"scenario_config": '{"play": {"play_deg": "wide"}}'}}, problems)
    assert est == load_session_profile("replay").estimator_config() and "sim.scenario_config" in problems[0]


def _raw_log(path, stamps_ns: list[int], log_times: list[int] | None = None) -> None:
    """Robot states as another recorder might write them: JSON, whatever the stamps say."""
    buf = io.BytesIO()
    w = Writer(buf, compression=CompressionType.NONE)
    w.start(profile="", library="test")
    schema = w.register_schema("vtloc.RobotState", "jsonschema", b"{}")
    channel = w.register_channel("/robot/state", "json", schema)
    times = log_times or [1_000_000_000 + k * 8_000_000 for k in range(len(stamps_ns))]
    for stamp, log_time in zip(stamps_ns, times):
        body = {"stamp_ns": stamp, "world_T_hand": np.eye(4).tolist(), "joints_rad": [0.0] * 6}
        w.add_message(channel, log_time, json.dumps(body).encode(), 0)
    w.finish()
    path.write_bytes(buf.getvalue())


def test_stamps_outside_the_plausible_range_are_bad_messages_and_problems(tmp_path):
    path = tmp_path / "stamps.mcap"
    good = [1_000_000_000 + k * 8_000_000 for k in range(5)]
    _raw_log(path, [*good[:2], 2 ** 70, *good[2:]])
    report = inspect_log(path)
    assert report["records"] == {"RobotState": 5}
    assert report["skipped"] == {"/robot/state": 1}
    assert any("bad message" in p for p in report["problems"])
    states = list(LogReader(path).records())
    span_s = (states[-1].stamp_ns - states[0].stamp_ns) / 1e9
    assert 0 < span_s < 1.0                                     # not -1.18e12 s
    late = tmp_path / "late.mcap"
    _raw_log(late, good, log_times=[*good[:4], 2 ** 63 + 7])
    assert any("implausible log times" in p for p in inspect_log(late, decode=False)["problems"])


def test_a_log_closed_as_partial_says_so_in_inspect(tmp_path, log_kit):
    rig = log_kit.tiny_rig()
    path = tmp_path / "p.mcap"
    writer = LogWriter(path, rig=rig)
    for record in log_kit.make_records(rig, 2):
        writer.write(record)
    writer.close(partial={"reason": "interrupted by SIGINT", "input_covered_s": "0.033"})
    report = inspect_log(path)
    assert not report["complete"] and report["partial"]["reason"] == "interrupted by SIGINT"
    assert report["problems"][0].startswith("partial: reason interrupted by SIGINT")
    assert LogReader(path).complete                     # the file itself is whole: only its content is short


def test_inspect_says_each_problem_once(tmp_path, log_kit, capsys):
    from vtloc.fusion.cli.main import main

    rig = log_kit.tiny_rig()
    path = log_kit.write_log(tmp_path / "t.mcap", log_kit.make_records(rig, 4), rig=rig)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size * 2 // 3])
    assert main(["inspect", str(cut)]) == 0
    out = capsys.readouterr()
    assert out.err == ""                                   # no warning beside the report ...
    assert out.out.count("incomplete:") == 1               # ... which lists the problem, once
