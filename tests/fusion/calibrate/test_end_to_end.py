"""The calibration commands end to end on one short rendered ``handeye`` session (8 views, 3 touches, small
cameras) against its truth: hand-eye (rig out, report, JSON), latencies, the gel mount; the same log
rewritten as another recorder would (colour and PoseInFrame only, no metadata) calibrates the same; and
bad input gets an error naming its cause.

The session is short, so the tolerances are looser than the acceptance figures, which ``vtloc bench
calibration`` measures on full sessions."""

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml
from mcap.writer import Writer

from vtloc.frontends.core.poses import inverse, matrix_to_rotvec, pose_distance_m_rad
from vtloc.frontends.core.records import GelSightFrame
from vtloc.frontends.core.rig import load_rig
from vtloc.frontends.core.typed_config import to_dict
from vtloc.fusion.calibrate.contacts import CONTACT_AREA_PX, contact_area_px
from vtloc.fusion.log.reader import LogReader

VTLOC = [sys.executable, "-m", "vtloc.fusion.cli.main"]
BOARD = "charuco:9x7,30,22,DICT_4X4_50"


def _z(truth, est, cov):
    """The error [ω, v] of truth⁻¹·estimate over its σ, per component."""
    E = inverse(np.asarray(truth)) @ np.asarray(est)
    return np.r_[matrix_to_rotvec(E[:3, :3]), E[:3, 3]] / np.sqrt(np.diag(np.asarray(cov)))


def _vtloc(*args):
    return subprocess.run([*VTLOC, *map(str, args)], capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def truth(sim_calibration_log):
    with LogReader(sim_calibration_log.path) as reader:
        return json.loads(reader.metadata["sim"]["cell_truth"])


@pytest.fixture(scope="module")
def hand_eye(sim_calibration_log, tmp_path_factory):
    out = tmp_path_factory.mktemp("hand_eye")
    r = _vtloc("calibrate-hand-eye", sim_calibration_log.path, "--board", BOARD, "--camera", "all",
               "--out", out / "rig.yaml", "--json", out / "he.json", "--no-progress")
    assert r.returncode == 0, r.stderr[-3000:]
    return out, r.stdout


def test_hand_eye_writes_a_rig_that_loads_with_the_truth_close(hand_eye, truth):
    out, stdout = hand_eye
    rig = load_rig(out / "rig.yaml")
    summary = json.loads((out / "he.json").read_text())
    assert (out / "rig.png").stat().st_size > 10_000
    for name in ("rgbd", "wide"):
        dt, da = pose_distance_m_rad(np.asarray(truth["cameras"][name]["hand_T_cam_true"]), rig.hand_T_cam_matrix(name))
        assert 1e3 * dt < 1.0 and np.degrees(da) < 0.2, (name, 1e3 * dt, np.degrees(da))
        cam = summary["cameras"][name]
        assert cam["views_used"] >= 6 and len(cam["closed_forms"]) == 5
        unc = rig.calibration_uncertainty.camera(name)
        assert unc.hand_T_cam_sigma_mm == pytest.approx(max(cam["sigma_mm"]))
        # a short session at 320x240 (the wide camera keeps only about 6 views): σ up to a millimetre or so,
        # and the error within it
        assert 0 < unc.hand_T_cam_sigma_mm < 2.0 and 0 < unc.hand_T_cam_sigma_deg < 0.3
        z = _z(truth["cameras"][name]["hand_T_cam_true"], cam["hand_T_cam"], cam["cov"])
        assert np.all(np.abs(z) < 3.0), (name, z)
    assert "closed forms" in stdout and "tsai" in stdout and "daniilidis" in stdout


def test_latencies_and_the_gel_mount_follow(sim_calibration_log, hand_eye, truth, tmp_path):
    out, _ = hand_eye
    r = _vtloc("calibrate-latency", sim_calibration_log.path, "--board", BOARD, "--rig", out / "rig.yaml",
               "--out", tmp_path / "rig2.yaml", "--json", tmp_path / "lat.json", "--no-progress")
    assert r.returncode == 0, r.stderr[-3000:]
    rig = load_rig(tmp_path / "rig2.yaml")
    for name in ("rgbd", "wide"):
        unc = rig.calibration_uncertainty.camera(name)
        error = abs(unc.latency_ms - truth["cameras"][name]["latency_ms"])
        # the wide camera sees the board small at 320x240: its moves scatter, and its σ says so
        assert error < 3.0 and 0 < unc.latency_sigma_ms < 10.0 and error < 3 * unc.latency_sigma_ms, (name, unc)
    gel = rig.calibration_uncertainty.gelsight
    assert abs(gel.latency_ms - truth["gelsight"]["latency_ms"]) < 3.0
    r = _vtloc("calibrate-gel-mount", sim_calibration_log.path, "--object", sim_calibration_log.object_mesh,
               "--board", BOARD, "--rig", tmp_path / "rig2.yaml", "--out", tmp_path / "rig3.yaml",
               "--json", tmp_path / "gel.json")
    assert r.returncode == 0, r.stderr[-3000:]
    rig = load_rig(tmp_path / "rig3.yaml")
    # three touches, not all with a first depth, leave the gel's tilt weakly fixed: the error is bounded
    # loosely and must lie within the σ the fit reports
    dt, da = pose_distance_m_rad(np.asarray(truth["gelsight"]["hand_T_gel_true"]), rig.hand_T_gel_matrix())
    assert 1e3 * dt < 1.0 and np.degrees(da) < 2.0, (1e3 * dt, np.degrees(da))
    report = json.loads((tmp_path / "gel.json").read_text())
    assert sum(t["residual_mm"] is not None for t in report["touches"]) == 3
    assert all(t["residual_mm"] < 0.2 for t in report["touches"])
    z = _z(truth["gelsight"]["hand_T_gel_true"], report["hand_T_gel"], report["cov"])
    assert np.all(np.abs(z) < 3.0), z
    assert rig.calibration_uncertainty.gelsight.hand_T_gel_sigma_mm == pytest.approx(max(report["sigma_mm"]))


def _first_contact_ns(path) -> int:
    """The stamp of the log's first GelSight frame in contact (the first touch)."""
    background = None
    with LogReader(path) as reader:
        for record in reader.records():
            if isinstance(record, GelSightFrame):
                if background is None:
                    background = record.image
                elif contact_area_px(record.image, background) > CONTACT_AREA_PX:
                    return record.stamp_ns
    raise AssertionError("the session never touched")


def _foreign_copy(src, dst):
    """The log as another recorder writes a hand-eye session: colour (CompressedImage, each frame's own
    stamp) and PoseInFrame hand poses only, no metadata, no rig, no /robot/state, no GelSight, and so
    nothing from the first touch on (without the GelSight a loaded wrist's holds cannot be told from views)."""
    end = _first_contact_ns(src) - int(1e9)
    reader = LogReader(src)
    keep = [t for t in reader.topics() if t.endswith("/color") or t == "/robot/world_T_hand"]
    with open(dst, "wb") as f:
        writer = Writer(f)
        writer.start()
        schemas, channels = {}, {}
        for raw in reader.raw_messages(keep):
            if raw.log_time >= end:
                break
            if raw.topic not in channels:
                if raw.schema.name not in schemas:
                    schemas[raw.schema.name] = writer.register_schema(raw.schema.name, raw.schema.encoding,
                                                                      raw.schema.data)
                channels[raw.topic] = writer.register_channel(raw.topic, raw.schema.message_encoding,
                                                              schemas[raw.schema.name])
            writer.add_message(channels[raw.topic], raw.log_time, raw.data, raw.publish_time)
        writer.finish()


def test_a_log_from_another_recorder_calibrates_the_same(sim_calibration_log, hand_eye, tmp_path):
    out, _ = hand_eye
    foreign = tmp_path / "foreign.mcap"
    _foreign_copy(sim_calibration_log.path, foreign)
    reader = LogReader(foreign)
    assert reader.rig is None and not reader.metadata and "/robot/state" not in reader.topics()
    r = _vtloc("calibrate-hand-eye", foreign, "--board", BOARD, "--out", tmp_path / "rig.yaml")
    assert r.returncode == 1 and "records no rig" in r.stderr and "--rig" in r.stderr
    # the intrinsics (and latencies) come from --rig: the rig the native log records
    (tmp_path / "recorded.yaml").write_text(yaml.safe_dump(to_dict(LogReader(sim_calibration_log.path).rig)))
    r = _vtloc("calibrate-hand-eye", foreign, "--board", BOARD, "--rig", tmp_path / "recorded.yaml",
               "--out", tmp_path / "rig.yaml", "--no-progress")
    assert r.returncode == 0, r.stderr[-3000:]
    native, other = load_rig(out / "rig.yaml"), load_rig(tmp_path / "rig.yaml")
    for name in ("rgbd", "wide"):
        dt, da = pose_distance_m_rad(native.hand_T_cam_matrix(name), other.hand_T_cam_matrix(name))
        # the same frames and poses of the same views: the same calibration
        assert 1e3 * dt < 0.01 and np.degrees(da) < 0.002, (name, 1e3 * dt, np.degrees(da))


@pytest.mark.parametrize("args, message", [
    (["--board", "charuco:9x7,30,22,DICT_FOO"], "unknown ArUco dictionary 'DICT_FOO'"),
    (["--board", BOARD, "--camera", "left"], "camera left: rig 'ur5e_collocated' has no such camera (has rgbd, wide)"),
    (["--board", "charuco:9x7,30,22,DICT_5X5_100"], "was never detected"),
])
def test_bad_input_names_its_cause(sim_calibration_log, tmp_path, args, message):
    r = _vtloc("calibrate-hand-eye", sim_calibration_log.path, *args, "--out", tmp_path / "rig.yaml")
    assert r.returncode == 1, r.stdout
    assert message in r.stderr, r.stderr
    assert not (tmp_path / "rig.yaml").exists()
