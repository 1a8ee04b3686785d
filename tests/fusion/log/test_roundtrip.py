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

from vtloc.frontends.core.errors import LogError
from vtloc.frontends.core.records import CameraFrame, RobotState
from vtloc.fusion.log import topics
from vtloc.fusion.log.estimates import LoggedEstimate
from vtloc.fusion.log.reader import LogReader
from vtloc.fusion.log.writer import LogWriter, object_metadata


@pytest.mark.parametrize("color_encoding", ["raw", "jpeg"])
def test_every_record_type_round_trips(tmp_path, color_encoding, log_kit):
    rig = log_kit.tiny_rig()
    records = log_kit.make_records(rig, frames=4)
    path = log_kit.write_log(tmp_path / "log.mcap", records, rig=rig, color_encoding=color_encoding)
    reader = LogReader(path)
    assert reader.complete and not reader.problems
    got = list(reader.records())
    assert len(got) == len(records) and reader.skipped == {}
    by_key = {log_kit.key(r): r for r in got}
    tol = 6.0 if color_encoding == "jpeg" else None   # JPEG q95 of a smooth image: mean error ~1 DN
    for rec in records:
        log_kit.assert_same(rec, by_key[log_kit.key(rec)], jpeg_tol=tol)
    stamps = [r.stamp_ns for r in got]
    assert stamps == sorted(stamps)


def test_records_come_out_in_log_time_order_when_written_out_of_order(tmp_path, log_kit):
    rig = log_kit.tiny_rig()
    records = log_kit.make_records(rig, frames=6, seed=1)
    order = np.random.default_rng(3).permutation(len(records))
    path = log_kit.write_log(tmp_path / "log.mcap", [records[i] for i in order], rig=rig,
                     color_encoding="raw", chunk_size=4096)
    got = list(LogReader(path).records())
    stamps = [r.stamp_ns for r in got]
    assert stamps == sorted(stamps) and len(got) == len(records)
    by_key = {log_kit.key(r): r for r in got}
    for rec in records:
        log_kit.assert_same(rec, by_key[log_kit.key(rec)])


def test_metadata_rig_calibration_and_foxglove_decoding(tmp_path, log_kit):
    rig = log_kit.tiny_rig()
    mesh = tmp_path / "part.stl"
    mesh.write_bytes(b"solid part\nendsolid part\n")
    path = log_kit.write_log(tmp_path / "log.mcap", log_kit.make_records(rig, 2), rig=rig,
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


def test_estimates_overlays_and_mesh(tmp_path, log_kit):
    rng = np.random.default_rng(5)
    T = log_kit.random_pose(rng)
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


def test_copy_from_keeps_inputs_and_replaces_estimates(tmp_path, log_kit):
    rig = log_kit.tiny_rig()
    records = log_kit.make_records(rig, 3)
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
    by_key = {log_kit.key(r): r for r in got}
    for rec in records:
        log_kit.assert_same(rec, by_key[log_kit.key(rec)])
    assert reader.topic_info()[topics.TF_STATIC].messages == 1   # not doubled by the copy


def test_writer_finishes_the_file_on_exception_and_on_garbage_collection(tmp_path, log_kit):
    rig = log_kit.tiny_rig()
    records = log_kit.make_records(rig, 2)
    path = tmp_path / "crash.mcap"
    with pytest.raises(RuntimeError), LogWriter(path, rig=rig) as log:
        for rec in records:
            log.write(rec)
        raise RuntimeError("the session failed")
    reader = LogReader(path)
    assert reader.complete and len(list(reader.records())) == len(records)
    assert "the session failed" in reader.partial["reason"]      # finished on an error: marked partial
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
    assert "never closed" in reader2.partial["reason"]


def test_periodic_flush_makes_records_readable_while_recording(tmp_path, caplog, log_kit):
    rig = log_kit.tiny_rig()
    records = log_kit.make_records(rig, 5)
    path = tmp_path / "live.mcap"
    log = LogWriter(path, rig=rig, color_encoding="raw", flush_every_records=len(records) // 5)
    for rec in records:
        log.write(rec)
    # the file is still open (no footer), as after a crash: everything flushed so far is readable in the file
    # being written, and nothing is at the target yet
    assert not path.exists() and log.writing_path.parent == path.parent
    with caplog.at_level(logging.WARNING, logger="vtloc.fusion.log.reader"):
        reader = LogReader(log.writing_path)
        got = list(reader.records())
    assert not reader.complete and "truncated" in caplog.text
    assert len(got) >= len(records) - len(records) // 5
    log.close()
    log.close()   # idempotent
    assert LogReader(path).complete and LogReader(path).partial is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["live.mcap"]    # no temporary or lock file left


def test_reading_streams_with_bounded_memory(tmp_path, log_kit):
    """Peak memory while decoding holds about one chunk and a few frames: it does not grow with the log."""
    import tracemalloc

    rng = np.random.default_rng(9)

    def peak_bytes(n_frames: int) -> tuple[int, int]:
        frames = [CameraFrame(1000 + k, "rgbd", rng.integers(0, 256, (120, 160, 3), dtype=np.uint8))
                  for k in range(n_frames)]
        path = log_kit.write_log(tmp_path / f"log{n_frames}.mcap", frames, color_encoding="raw", chunk_size=64 * 1024)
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


def test_badly_ordered_log_beyond_the_reorder_buffer_is_read_with_a_warning(tmp_path, caplog, log_kit):
    rng = np.random.default_rng(10)
    frames = [CameraFrame(int(t), "rgbd", rng.integers(0, 256, (24, 32, 3), dtype=np.uint8))
              for t in rng.permutation(30) + 1]
    path = log_kit.write_log(tmp_path / "shuffled.mcap", frames, color_encoding="raw", chunk_size=2500)
    in_order = [r.stamp_ns for r in LogReader(path).records()]
    assert in_order == sorted(in_order)           # the chunk index knows every start time: exact order
    with caplog.at_level(logging.WARNING, logger="vtloc.fusion.log.reader"):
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
        seen = [r.stamp_ns for r in LogReader(log.writing_path).records()]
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
        "from vtloc.frontends.core.records import RobotState\n"
        "from vtloc.fusion.log.writer import LogWriter\n"
        f"log = LogWriter({str(path)!r})\n"
        "for k in range(3):\n"
        "    log.write(RobotState(k + 1, np.eye(4)))\n"
        "raise SystemExit('the session crashed')\n"
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and "the session crashed" in proc.stderr
    reader = LogReader(path)
    assert reader.complete and [r.stamp_ns for r in reader.records()] == [1, 2, 3]
    assert reader.partial is not None           # nobody closed it: the finalizer marks it partial
