"""What a bag lacks, and what vtloc does about it: ``vtloc inspect BAG`` names which topic feeds which
input and what is missing; a bag without its robot kinematics is refused with that list (one line, exit
1, no traceback, no output written); anything else that is missing is reported and the replay goes on.

The bags are written with rosbags from the sim log (see ``conftest``); the replays here cover a short
time range, since what they check is that they run and what they report.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from vtloc.frontends.core.errors import ConfigError, LogError, MissingTopicError
from vtloc.frontends.core.records import GelSightFrame
from vtloc.fusion.cli import main as cli
from vtloc.fusion.cli.inspect import inspect_log
from vtloc.fusion.log.source import is_ros2_bag, open_log
from vtloc.fusion.session.replay import replay_log

RS_DEPTH = "/camera/camera/aligned_depth_to_color/image_raw"


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    try:
        code = cli.main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


def short_map(bag_kit, name: str, start_s: float = 0.0, end_s: float = 1.2, **changes):
    return bag_kit.map_file(name, time_range={"start_s": start_s, "end_s": end_s}, **changes)


def status(reader, name: str) -> str:
    return next(i.status for i in reader.inputs if i.input == name)


def test_missing_topics_are_reported_by_name_and_the_replay_goes_on(bag_kit, tmp_path, capsys):
    bag = bag_kit.write(tmp_path / "no_depth", raw_rgbd=False, drop=(RS_DEPTH,))
    code, out, _err = run_cli(capsys, "inspect", bag)           # the default map: no wide camera bound
    assert code == 0
    assert "camera rgbd depth" in out and "missing" in out and RS_DEPTH in out
    assert "missing input: camera wide <- (no topic): not in the topic map" in out
    assert "camera rgbd color | /camera/camera/color/image_raw/compressed" in out
    assert "cannot replay" not in out
    result = replay_log(bag, tmp_path / "out.mcap", modes=("fused",),
                        topic_map=short_map(bag_kit, "default_short", wide=False))
    missing = result.diagnostics["missing"]
    assert "no camera/wide stream in the log" in missing, missing
    assert result.diagnostics["counts"]["frames"] > 0


@pytest.mark.parametrize("fault", ["no_tf", "empty_tf"])
def test_a_bag_without_its_kinematics_is_refused_with_the_list(fault, bag_kit, tmp_path, capsys):
    options = {"drop": ("/tf",)} if fault == "no_tf" else {"empty_tf": True}
    bag = bag_kit.write(tmp_path / fault, raw_rgbd=False, **options)
    reader = open_log(bag)
    assert status(reader, "robot kinematics") == ("missing" if fault == "no_tf" else "empty")
    with pytest.raises(MissingTopicError, match=r"robot kinematics <- /tf: (missing|empty)") as err:
        replay_log(bag, tmp_path / "out.mcap")
    assert "/camera/camera/color/image_raw/compressed" in str(err.value)      # what the bag has
    assert not (tmp_path / "out.mcap").exists()

    code, out, _err = run_cli(capsys, "inspect", bag)
    assert code == 0 and "cannot replay: robot kinematics <- /tf" in out
    code, _out, err = run_cli(capsys, "replay", bag, "--out", tmp_path / "cli.mcap")
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and lines[0].startswith("vtloc: error: ") and "Traceback" not in err
    assert "robot kinematics" in lines[0]


def test_a_tf_tree_without_the_hand_is_refused_naming_the_transforms_it_has(bag_kit, tmp_path):
    bag = bag_kit.write(tmp_path / "tf", raw_rgbd=False)
    reader = open_log(bag, bag_kit.map_file("flange", hand_frame="flange"))
    item = next(i for i in reader.inputs if i.role == "kinematics")
    assert item.status == "unusable" and "base_link -> flange" in item.detail and "base_link->tool0" in item.detail
    with pytest.raises(MissingTopicError, match="no transform base_link -> flange"):
        reader.records()


def test_zero_gelsight_stamps_take_the_log_time(bag_kit, tmp_path, capsys):
    bag = bag_kit.write(tmp_path / "zero", raw_rgbd=False, zero_gelsight_stamps=True)
    reader = open_log(bag, bag_kit.map_file("zero"))
    gel = [r for r in reader.records() if isinstance(r, GelSightFrame)]
    original = [r for r in bag_kit.records if isinstance(r, GelSightFrame)]
    assert [g.stamp_ns for g in gel] == [g.stamp_ns for g in original] and len(gel) > 0
    assert all(np.array_equal(a.image, b.image) for a, b in zip(gel, original))
    assert any("/gsmini/image_raw" in n and "zero header stamp" in n for n in reader.notes)
    code, out, _err = run_cli(capsys, "inspect", bag, "--map", bag_kit.map_file("zero"))
    assert code == 0 and "zero header stamp" in out
    touch = short_map(bag_kit, "zero_touch", 2.8, 4.0)
    result = replay_log(bag, tmp_path / "out.mcap", modes=("fused",), topic_map=touch)
    assert result.diagnostics["counts"]["gelsight_frames"] == len(gel)


def test_unknown_message_types_are_listed_and_never_stop_the_bag(bag_kit, tmp_path, capsys):
    # MCAP: the unknown type's definition is embedded, so it is known, but no input reads it
    bag = bag_kit.write(tmp_path / "extra", raw_rgbd=False, unknown_topic=True)
    report = inspect_log(bag, decode=False, topic_map=bag_kit.map_file("extra"))
    assert any(t["topic"] == "/lab/gripper_state" and t["schema"] == "lab_msgs/msg/GripperState"
               for t in report["topics"])
    assert all(i["status"] == "ok" for i in report["inputs"]) and not report["problems"]
    # Humble sqlite3: no definitions at all; a GelSight bound to that topic is unusable, the replay goes on
    bag = bag_kit.write(tmp_path / "extra_humble", storage="sqlite3", distro="humble", raw_rgbd=False,
                        unknown_topic=True, humble=True)
    gel_map = short_map(bag_kit, "gel_unknown", gelsight={"image": "/lab/gripper_state"})
    reader = open_log(bag, gel_map)
    assert status(reader, "gelsight") == "unknown type"
    result = replay_log(bag, tmp_path / "out.mcap", modes=("fused",), topic_map=gel_map)
    assert "no gelsight stream in the log (no touch: vision only)" in result.diagnostics["missing"]
    code, out, _err = run_cli(capsys, "inspect", bag, "--map", gel_map)
    assert code == 0 and "gelsight <- /lab/gripper_state: unknown type" in out


def test_a_bare_mcap_file_is_a_bag_and_a_vtloc_log_is_not(bag_kit, sim_log, tmp_path):
    bag = bag_kit.write(tmp_path / "bare_src", raw_rgbd=False)
    bare = tmp_path / "bare.mcap"
    bare.write_bytes(next(bag.glob("*.mcap")).read_bytes())
    assert is_ros2_bag(bare) and is_ros2_bag(bag) and not is_ros2_bag(sim_log)
    a = [type(r).__name__ for r in open_log(bare, bag_kit.map_file("bare")).records()]
    b = [type(r).__name__ for r in open_log(bag, bag_kit.map_file("bare")).records()]
    assert a == b and len(a) > 0
    with pytest.raises(ConfigError, match="topic map applies to ROS 2 bags"):
        open_log(sim_log, "default")
    (tmp_path / "folder").mkdir()
    with pytest.raises(LogError, match="not a ROS 2 bag"):
        open_log(tmp_path / "folder")


def test_the_topic_map_refuses_unknown_keys_naming_them(bag_kit, tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("cameras:\n  rgbd:\n    color: /c\n    colour_stamp: {source: log}\n")
    with pytest.raises(ConfigError, match=r"unknown key cameras\.rgbd\.colour_stamp"):
        open_log(bag_kit.write(tmp_path / "b", raw_rgbd=False), bad)
    code, _out, err = run_cli(capsys, "inspect", tmp_path / "b", "--map", bad)
    assert code == 1 and "colour_stamp" in err and "Traceback" not in err


def test_inspect_json_names_each_input(bag_kit, tmp_path, capsys):
    bag = bag_kit.write(tmp_path / "j", raw_rgbd=False)
    code, out, _err = run_cli(capsys, "inspect", bag, "--no-decode", "--json", "-")
    report = json.loads(out)
    assert code == 0 and report["kind"] == "ros2 bag"
    inputs = {i["input"]: i for i in report["inputs"]}
    assert inputs["robot kinematics"]["topic"] == "/tf" and inputs["robot kinematics"]["status"] == "ok"
    assert inputs["gelsight"]["topic"] == "/gsmini/image_raw"
    assert inputs["camera wide"]["status"] == "not in the topic map"


def test_the_controllers_tcp_on_tf_gives_the_same_hand_poses(bag_kit, tmp_path):
    from vtloc.frontends.core.records import RobotState

    bag = bag_kit.write(tmp_path / "tcp", raw_rgbd=False, kinematics="tool0_controller")
    reader = open_log(bag, bag_kit.map_file("tcp", kinematics={"source": "tool0_controller"}))
    got = [r for r in reader.records() if isinstance(r, RobotState)]
    want = [r for r in bag_kit.records if isinstance(r, RobotState)]
    assert [r.stamp_ns for r in got] == [r.stamp_ns for r in want]
    assert max(np.abs(a.world_T_hand - b.world_T_hand).max() for a, b in zip(got, want)) < 1e-12
