"""Write → read round trips of every record type, estimates, metadata, ordering and exit paths."""

from __future__ import annotations

import gc
import hashlib
import json
import logging

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from vtloc.frontends import typed_config
from vtloc.frontends.errors import LogError
from vtloc.frontends.records import CameraFrame, GelSightFrame, GelSightTruth, GroundTruth, RobotState
from vtloc.frontends.rig import RigConfig, load_rig
from vtloc.fusion import topics
from vtloc.fusion.mcap_estimates import LoggedEstimate
from vtloc.fusion.mcap_reader import LogReader
from vtloc.fusion.mcap_writer import LogWriter, object_metadata


def tiny_rig() -> RigConfig:
    """The default rig with 32x24 images, so logs stay small."""
    data = typed_config.to_dict(load_rig())
    for cam in data["cameras"]:
        cam.update(width=32, height=24, cx=15.5, cy=11.5, fx=cam["fx"] / 20, fy=cam["fy"] / 20)
    data["gelsight"].update(width=20, height=16)
    return typed_config.from_dict(RigConfig, data)


def random_pose(rng) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(0, 1.0, 3)).as_matrix()
    T[:3, 3] = rng.normal(0, 0.5, 3)
    return T


def smooth_rgb(rng, h, w) -> np.ndarray:
    """A smooth image (JPEG-friendly) plus mild noise."""
    yy, xx = np.mgrid[0:h, 0:w]
    base = np.stack([xx * 255 / w, yy * 255 / h, (xx + yy) * 127 / (w + h)], axis=2)
    return np.clip(base + rng.normal(0, 2, base.shape), 0, 255).astype(np.uint8)


def make_records(rig: RigConfig, frames: int, seed: int = 0) -> list:
    """Every record type at each of ``frames`` stamps, written in stamp order."""
    rng = np.random.default_rng(seed)
    out = []
    gs = rig.gelsight
    for k in range(frames):
        stamp = 1_700_000_000_000_000_000 + k * 33_333_333 + int(rng.integers(0, 1000))
        out.append(RobotState(stamp, random_pose(rng), rng.normal(0, 2, 6)))
        for cam in rig.cameras:
            depth = rng.integers(0, 65535, (cam.height, cam.width), dtype=np.uint16) if cam.has_depth else None
            out.append(CameraFrame(stamp, cam.name, smooth_rgb(rng, cam.height, cam.width), depth))
        out.append(GelSightFrame(stamp, rng.integers(0, 256, (gs.height, gs.width, 3), dtype=np.uint8)))
        out.append(GroundTruth(stamp, random_pose(rng), random_pose(rng), bool(k % 2)))
        normals = rng.normal(size=(gs.height, gs.width, 3)).astype(np.float32)
        out.append(GelSightTruth(stamp, rng.random((gs.height, gs.width), dtype=np.float32), normals,
                                 rng.random((gs.height, gs.width)) > 0.5))
    return out


def key(rec) -> tuple:
    return type(rec).__name__, rec.stamp_ns, getattr(rec, "camera_id", getattr(rec, "sensor_id", ""))


def assert_same(a, b, jpeg_tol: float | None = None) -> None:
    """Records equal bit for bit; camera color within ``jpeg_tol`` (mean abs) when it was JPEG."""
    assert type(a) is type(b) and a.stamp_ns == b.stamp_ns
    if isinstance(a, CameraFrame):
        assert a.camera_id == b.camera_id and a.rgb.shape == b.rgb.shape and b.rgb.dtype == np.uint8
        if jpeg_tol is None:
            assert np.array_equal(a.rgb, b.rgb)
        else:
            assert np.abs(a.rgb.astype(float) - b.rgb).mean() < jpeg_tol
        assert (a.depth_mm is None) == (b.depth_mm is None)
        if a.depth_mm is not None:
            assert b.depth_mm.dtype == np.uint16 and np.array_equal(a.depth_mm, b.depth_mm)
    elif isinstance(a, GelSightFrame):
        assert a.sensor_id == b.sensor_id and np.array_equal(a.image, b.image)
    elif isinstance(a, RobotState):
        assert np.array_equal(a.world_T_hand, b.world_T_hand) and np.array_equal(a.joints_rad, b.joints_rad)
    elif isinstance(a, GroundTruth):
        assert np.array_equal(a.world_T_obj, b.world_T_obj) and np.array_equal(a.world_T_hand, b.world_T_hand)
        assert a.in_contact == b.in_contact
    elif isinstance(a, GelSightTruth):
        assert b.depth_mm.dtype == np.float32 and np.array_equal(a.depth_mm, b.depth_mm)
        assert np.array_equal(a.normals, b.normals) and np.array_equal(np.asarray(a.mask), b.mask)
    else:
        raise AssertionError(f"unexpected record {type(a)}")


def write_log(path, records, rig=None, **kw):
    with LogWriter(path, rig=rig, **kw) as log:
        for rec in records:
            log.write(rec)
    return path


@pytest.mark.parametrize("color_encoding", ["raw", "jpeg"])
def test_every_record_type_round_trips(tmp_path, color_encoding):
    rig = tiny_rig()
    records = make_records(rig, frames=4)
    path = write_log(tmp_path / "log.mcap", records, rig=rig, color_encoding=color_encoding)
    reader = LogReader(path)
    assert reader.complete and not reader.problems
    got = list(reader.records())
    assert len(got) == len(records) and reader.skipped == {}
    by_key = {key(r): r for r in got}
    tol = 6.0 if color_encoding == "jpeg" else None   # JPEG q95 of a smooth image: mean error ~1 DN
    for rec in records:
        assert_same(rec, by_key[key(rec)], jpeg_tol=tol)
    stamps = [r.stamp_ns for r in got]
    assert stamps == sorted(stamps)


def test_records_come_out_in_log_time_order_when_written_out_of_order(tmp_path):
    rig = tiny_rig()
    records = make_records(rig, frames=6, seed=1)
    order = np.random.default_rng(3).permutation(len(records))
    path = write_log(tmp_path / "log.mcap", [records[i] for i in order], rig=rig,
                     color_encoding="raw", chunk_size=4096)
    got = list(LogReader(path).records())
    stamps = [r.stamp_ns for r in got]
    assert stamps == sorted(stamps) and len(got) == len(records)
    by_key = {key(r): r for r in got}
    for rec in records:
        assert_same(rec, by_key[key(rec)])


def test_metadata_rig_calibration_and_foxglove_decoding(tmp_path):
    rig = tiny_rig()
    mesh = tmp_path / "part.stl"
    mesh.write_bytes(b"solid part\nendsolid part\n")
    path = write_log(tmp_path / "log.mcap", make_records(rig, 2), rig=rig,
                     metadata={"object": object_metadata("part", mesh), "scenario": {"seed": 7}})
    reader = LogReader(path)
    assert reader.rig == rig
    assert reader.metadata["vtloc"]["version"]
    assert reader.metadata["object"] == {"name": "part", "path": str(mesh),
                                         "sha256": hashlib.sha256(mesh.read_bytes()).hexdigest()}
    assert reader.metadata["scenario"] == {"seed": "7"}
    for cam in rig.cameras:
        assert topics.camera_calibration(cam.name) in reader.topics()
    # Foxglove's view of the file: mcap's own indexed reader decodes every protobuf message from the
    # schemas stored in the log, so the log opens as it is.
    decoded = {}
    factory = DecoderFactory()
    with open(path, "rb") as f:
        for schema, channel, msg in make_reader(f).iter_messages():
            if channel.message_encoding == "json":
                decoded[channel.topic] = json.loads(msg.data)
            else:
                decoded[channel.topic] = factory.decoder_for(channel.message_encoding, schema)(msg.data)
    assert set(decoded) == set(reader.topics())
    calib = decoded[topics.camera_calibration("rgbd")]
    assert list(calib.K) == pytest.approx([rig.camera("rgbd").fx, 0, 15.5, 0, rig.camera("rgbd").fy, 11.5, 0, 0, 1])
    assert {t.child_frame_id for t in decoded[topics.TF_STATIC].transforms} == {"rgbd", "wide", "gel"}


def test_estimates_overlays_and_mesh(tmp_path):
    rng = np.random.default_rng(5)
    T = random_pose(rng)
    cov = np.diag(rng.random(6))
    path = tmp_path / "est.mcap"
    with LogWriter(path) as log:
        log.write(RobotState(10, np.eye(4)))
        log.write_estimate(10, T, cov, {"gating": [{"accepted": False, "chi2": 31.5}], "counts": np.arange(3)})
        log.write_poe(10, "rgbd", [3.5, 4.25], goal_px=[5, 6])
        log.write_mesh(10, rng.random((4, 3)), [[0, 1, 2], [0, 2, 3]], T)
        with pytest.raises(LogError, match="face indices"):
            log.write_mesh(10, rng.random((3, 3)), [[0, 1, 3]], T)
    reader = LogReader(path)
    est = [r for r in reader.records(estimates=True) if isinstance(r, LoggedEstimate)]
    assert len(est) == 1
    assert np.array_equal(est[0].world_T_obj, T) and np.array_equal(est[0].covariance, cov)
    assert est[0].diagnostics == {"gating": [{"accepted": False, "chi2": 31.5}], "counts": [0, 1, 2]}
    assert not any(isinstance(r, LoggedEstimate) for r in reader.records())
    assert {topics.ESTIMATE_POSE, topics.estimate_poe("rgbd"), topics.ESTIMATE_MESH} <= set(reader.topics())


def test_copy_from_keeps_inputs_and_replaces_estimates(tmp_path):
    rig = tiny_rig()
    records = make_records(rig, 3)
    src = tmp_path / "src.mcap"
    with LogWriter(src, rig=rig, metadata={"object": {"name": "bolt"}}, color_encoding="raw") as log:
        for rec in records:
            log.write(rec)
        log.write_estimate(records[-1].stamp_ns, np.eye(4), np.eye(6), {"old": True})
    dst = tmp_path / "dst.mcap"
    with LogWriter(dst, rig=rig) as out:
        n = out.copy_from(LogReader(src))
        out.write_estimate(records[-1].stamp_ns, np.eye(4), 2 * np.eye(6), {"old": False})
    assert n > len(records)
    reader = LogReader(dst)
    assert reader.metadata["object"] == {"name": "bolt"}
    got = list(reader.records(estimates=True))
    est = [r for r in got if isinstance(r, LoggedEstimate)]
    assert len(est) == 1 and est[0].diagnostics == {"old": False}
    by_key = {key(r): r for r in got}
    for rec in records:
        assert_same(rec, by_key[key(rec)])
    assert reader.topic_info()[topics.TF_STATIC].messages == 1   # not doubled by the copy


def test_writer_finishes_the_file_on_exception_and_on_garbage_collection(tmp_path):
    rig = tiny_rig()
    records = make_records(rig, 2)
    path = tmp_path / "crash.mcap"
    with pytest.raises(RuntimeError), LogWriter(path, rig=rig) as log:
        for rec in records:
            log.write(rec)
        raise RuntimeError("the session failed")
    reader = LogReader(path)
    assert reader.complete and len(list(reader.records())) == len(records)
    with pytest.raises(LogError, match="closed"):
        log.write(records[0])

    path2 = tmp_path / "dropped.mcap"
    log2 = LogWriter(path2, rig=rig)
    for rec in records:
        log2.write(rec)
    del log2
    gc.collect()
    reader2 = LogReader(path2)
    assert reader2.complete and len(list(reader2.records())) == len(records)


def test_periodic_flush_makes_records_readable_while_recording(tmp_path, caplog):
    rig = tiny_rig()
    records = make_records(rig, 5)
    path = tmp_path / "live.mcap"
    log = LogWriter(path, rig=rig, color_encoding="raw", flush_every_records=len(records) // 5)
    for rec in records:
        log.write(rec)
    # the file is still open (no footer), as after a crash: everything flushed so far is readable
    with caplog.at_level(logging.WARNING, logger="vtloc.fusion.mcap_reader"):
        reader = LogReader(path)
        got = list(reader.records())
    assert not reader.complete and "truncated" in caplog.text
    assert len(got) >= len(records) - len(records) // 5
    log.close()
    log.close()   # idempotent
    assert LogReader(path).complete


def test_reading_streams_with_bounded_memory(tmp_path):
    """Peak memory while decoding holds about one chunk and a few frames: it does not grow with the log."""
    import tracemalloc

    rng = np.random.default_rng(9)

    def peak_bytes(n_frames: int) -> tuple[int, int]:
        frames = [CameraFrame(1000 + k, "rgbd", rng.integers(0, 256, (120, 160, 3), dtype=np.uint8))
                  for k in range(n_frames)]
        path = write_log(tmp_path / f"log{n_frames}.mcap", frames, color_encoding="raw", chunk_size=64 * 1024)
        total = sum(f.rgb.nbytes for f in frames)
        del frames
        reader = LogReader(path)
        tracemalloc.start()
        try:
            n = sum(1 for _ in reader.records())
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert n == n_frames
        return peak, total

    small, _ = peak_bytes(15)
    large, total = peak_bytes(60)                # 3.5 MB of frames
    assert large < 1.5 * small + 100_000, (small, large)
    assert large < total / 3, (large, total)


def test_badly_ordered_log_beyond_the_reorder_buffer_is_read_with_a_warning(tmp_path, caplog):
    rng = np.random.default_rng(10)
    frames = [CameraFrame(int(t), "rgbd", rng.integers(0, 256, (24, 32, 3), dtype=np.uint8))
              for t in rng.permutation(30) + 1]
    path = write_log(tmp_path / "shuffled.mcap", frames, color_encoding="raw", chunk_size=2500)
    in_order = [r.stamp_ns for r in LogReader(path).records()]
    assert in_order == sorted(in_order)           # the chunk index knows every start time: exact order
    with caplog.at_level(logging.WARNING, logger="vtloc.fusion.mcap_reader"):
        capped = [r.stamp_ns for r in LogReader(path, max_reorder_bytes=5000).records()]
    assert sorted(capped) == sorted(in_order) and "out of time order" in caplog.text


def test_background_flush_writes_records_while_the_session_is_idle(tmp_path):
    """One record and then silence: the flusher thread still puts it on disk before close()."""
    import time

    path = tmp_path / "idle.mcap"
    log = LogWriter(path, flush_interval_s=0.05, flush_every_records=10**6)
    log.write(RobotState(42, np.eye(4)))
    seen = []
    for _ in range(200):                     # poll (up to ~10 s on a loaded machine), no timing assertion
        seen = [r.stamp_ns for r in LogReader(path).records()]
        if seen:
            break
        time.sleep(0.05)
    assert seen == [42]
    log.close()
    assert LogReader(path).complete


def test_an_uncaught_exception_at_exit_still_leaves_a_complete_log(tmp_path):
    """No close(), no context manager: the process dies of an exception and the finalizer finishes the file."""
    import subprocess
    import sys

    path = tmp_path / "dying.mcap"
    script = (
        "import numpy as np\n"
        "from vtloc.frontends.records import RobotState\n"
        "from vtloc.fusion.mcap_writer import LogWriter\n"
        f"log = LogWriter({str(path)!r})\n"
        "for k in range(3):\n"
        "    log.write(RobotState(k + 1, np.eye(4)))\n"
        "raise SystemExit('the session crashed')\n"
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and "the session crashed" in proc.stderr
    reader = LogReader(path)
    assert reader.complete and [r.stamp_ns for r in reader.records()] == [1, 2, 3]
