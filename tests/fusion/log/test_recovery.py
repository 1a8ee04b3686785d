"""The reader on damaged and foreign logs: truncation, other recorders' layouts, missing topics, bad
frames, and a seeded fuzz loop of 1,000 mutations."""

from __future__ import annotations

import json
import logging
import signal
from contextlib import contextmanager

import cv2
import numpy as np
import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.reader import make_reader
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, IndexType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from vtloc.frontends.core.errors import LogError, MissingTopicError, VtlocError
from vtloc.frontends.core.records import CameraFrame, RobotState
from vtloc.fusion.log import topics
from vtloc.fusion.log.reader import LogReader


@contextmanager
def deadline(seconds: int):
    """Fail instead of hanging: a SIGALRM turns a stuck loop into an exception."""
    def on_alarm(signum, frame):
        raise TimeoutError(f"still running after {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


@pytest.fixture(scope="module")
def chunked_log(tmp_path_factory, log_kit):
    """A raw-color log of several small chunks, with its records and its chunk layout."""
    rig = log_kit.tiny_rig()
    records = log_kit.make_records(rig, frames=8, seed=11)
    path = log_kit.write_log(tmp_path_factory.mktemp("logs") / "chunked.mcap", records, rig=rig,
                     color_encoding="raw", chunk_size=3000)
    with open(path, "rb") as f:
        reader = make_reader(f)
        chunks = []
        for index in reader.get_summary().chunk_indexes:
            f.seek(index.chunk_start_offset + 9)   # past the opcode and length
            from mcap.data_stream import ReadDataStream
            from mcap.records import Chunk

            chunk = Chunk.read(ReadDataStream(f))
            n = sum(1 for r in breakup_chunk(chunk) if type(r).__name__ == "Message")
            chunks.append((index.chunk_start_offset + index.chunk_length, n))
    return path, records, chunks


def test_truncated_log_reads_up_to_its_last_complete_chunk(chunked_log, tmp_path, caplog, log_kit):
    path, records, chunks = chunked_log
    assert len(chunks) >= 5
    data = path.read_bytes()
    full = {log_kit.key(r): r for r in LogReader(path).records()}
    first_chunk_start = min(end for end, _ in chunks) - 100
    rng = np.random.default_rng(2024)
    cuts = sorted(rng.integers(first_chunk_start, len(data) - 1, 10))
    for cut in cuts:
        cut_path = tmp_path / f"cut_{cut}.mcap"
        cut_path.write_bytes(data[:cut])
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="vtloc.fusion.log.reader"):
            reader = LogReader(cut_path)
            got = list(reader.records())
        assert "truncated" in caplog.text, cut
        assert not reader.complete
        expected_messages = sum(n for end, n in chunks if end <= cut)
        assert reader.message_count == expected_messages, cut
        for rec in got:                        # every record returned is intact
            log_kit.assert_same(full[log_kit.key(rec)], rec)
        whole_records = [k for k in full if k[1] <= max((r.stamp_ns for r in got), default=-1)]
        assert len(got) == len(set(log_kit.key(r) for r in got))
        assert len(got) >= len(whole_records) - len(records) // 8   # at most the last stamp's records lost
        assert not reader.skipped


def _foreign_log(path, chunked: bool, indexed: bool, compression, with_metadata: bool, foreign_channel: bool):
    """A log from another recorder, written with mcap's own writer: images and a PoseInFrame robot pose."""
    rng = np.random.default_rng(1)
    writer = Writer(str(path), chunk_size=2000, compression=compression, use_chunking=chunked,
                    index_types=IndexType.ALL if indexed else IndexType.NONE,
                    repeat_channels=indexed, repeat_schemas=indexed, use_statistics=indexed,
                    use_summary_offsets=indexed)
    writer.start()
    ids = {}
    for cls in (CompressedImage, RawImage, PoseInFrame):
        ids[cls] = writer.register_schema(cls.DESCRIPTOR.full_name, "protobuf",
                                          build_file_descriptor_set(cls).SerializeToString())
    color = writer.register_channel("/cam/rgbd/color", "protobuf", ids[CompressedImage])
    depth = writer.register_channel("/cam/rgbd/depth", "protobuf", ids[RawImage])
    pose = writer.register_channel("/robot/world_T_hand", "protobuf", ids[PoseInFrame])
    if foreign_channel:
        other = writer.register_channel("/lidar/points", "cdr", 0)
        blob = writer.register_channel("/cam/rgbd/color_raw_bytes", "json", 0)
    if with_metadata:
        writer.add_metadata("session", {"operator": "someone else"})
        writer.add_attachment(0, 1, "notes.txt", "text/plain", b"an attachment the reader ignores")
    expected = []
    for k in range(5):
        t = 5_000_000 + k * 1_000_000
        rgb = np.full((12, 16, 3), 40 * k, np.uint8)
        _ok, png = cv2.imencode(".png", rgb)         # lossless, so the check below is exact
        msg = CompressedImage(data=png.tobytes(), format="png", frame_id="rgbd")
        msg.timestamp.FromNanoseconds(t)
        writer.add_message(color, t, msg.SerializeToString(), t)
        d = rng.integers(0, 3000, (12, 16), dtype=np.uint16)
        raw = RawImage(width=16, height=12, encoding="16UC1", step=32, data=d.tobytes(), frame_id="rgbd")
        raw.timestamp.FromNanoseconds(t)
        writer.add_message(depth, t, raw.SerializeToString(), t)
        p = PoseInFrame(frame_id="world")
        p.pose.position.x, p.pose.orientation.w = 0.1 * k, 1.0
        writer.add_message(pose, t, p.SerializeToString(), t)   # no timestamp: the log time stands in
        if foreign_channel:
            writer.add_message(other, t, b"\x00\x01\x02", t)
            writer.add_message(blob, t, b"not json", t)
        T = np.eye(4)
        T[0, 3] = 0.1 * k
        expected += [CameraFrame(t, "rgbd", rgb, d), RobotState(t, T)]
    writer.finish()
    return expected


@pytest.mark.parametrize("chunked,indexed,compression,with_metadata,foreign_channel", [
    (False, False, CompressionType.NONE, False, False),     # unchunked, unindexed, uncompressed
    (True, False, CompressionType.ZSTD, False, True),       # chunked but no index or summary
    (True, True, CompressionType.NONE, True, True),         # chunked, uncompressed
    (True, True, CompressionType.LZ4, True, False),         # lz4
    (False, True, CompressionType.NONE, False, True),       # unchunked with a summary
])
def test_logs_from_other_recorders_are_read(tmp_path, chunked, indexed, compression, with_metadata,
                                             foreign_channel, log_kit):
    path = tmp_path / "foreign.mcap"
    expected = _foreign_log(path, chunked, indexed, compression, with_metadata, foreign_channel)
    reader = LogReader(path)
    assert reader.complete and not reader.problems
    assert reader.rig is None
    got = list(reader.records(require=[topics.camera_color("rgbd"), topics.ROBOT_STATE]))
    assert len(got) == len(expected) and not reader.skipped
    by_key = {log_kit.key(r): r for r in got}
    for rec in expected:
        got_rec = by_key[log_kit.key(rec)]
        if isinstance(rec, RobotState):
            assert np.allclose(got_rec.world_T_hand, rec.world_T_hand, atol=1e-12)
        else:
            log_kit.assert_same(rec, got_rec)
    if with_metadata:
        assert reader.metadata["session"] == {"operator": "someone else"}


def test_missing_required_topics_are_named_with_what_the_log_has(chunked_log):
    path, _records, _chunks = chunked_log
    reader = LogReader(path)
    with pytest.raises(MissingTopicError) as err:
        list(reader.records(require=[topics.camera_color("rgbd"), "/cam/left/color", "/imu"]))
    text = str(err.value)
    assert "/cam/left/color" in text and "/imu" in text and "/cam/rgbd/color" not in text.split(";")[0]
    assert "/robot/state" in text.split("has:")[1]


def test_bad_frames_are_skipped_with_a_warning_and_counted(tmp_path, caplog):
    path = tmp_path / "bad.mcap"
    writer = Writer(str(path))
    writer.start()
    sid = writer.register_schema("foxglove.RawImage", "protobuf",
                                 build_file_descriptor_set(RawImage).SerializeToString())
    cid = writer.register_schema("foxglove.CompressedImage", "protobuf",
                                 build_file_descriptor_set(CompressedImage).SerializeToString())
    gel = writer.register_channel("/gelsight/image", "protobuf", sid)
    color = writer.register_channel("/cam/wide/color", "protobuf", cid)
    state = writer.register_channel("/robot/state", "json", 0)
    good = RawImage(width=4, height=2, encoding="rgb8", step=12, data=bytes(range(24)))
    short = RawImage(width=4, height=2, encoding="rgb8", step=12, data=bytes(20))
    writer.add_message(gel, 1, good.SerializeToString(), 1)
    writer.add_message(gel, 2, short.SerializeToString(), 2)
    writer.add_message(color, 3, CompressedImage(data=b"\xff\xd8garbage", format="jpeg").SerializeToString(), 3)
    writer.add_message(state, 4, b'{"stamp_ns": 4, "world_T_hand": [[1]], "joints_rad": []}', 4)
    writer.add_message(state, 5, json.dumps({"stamp_ns": 5, "world_T_hand": np.eye(4).tolist(),
                                             "joints_rad": [0] * 6}).encode(), 5)
    writer.finish()
    with caplog.at_level(logging.WARNING, logger="vtloc.fusion.log.reader"):
        reader = LogReader(path)
        got = list(reader.records())
    assert [type(r).__name__ for r in got] == ["GelSightFrame", "RobotState"]
    assert reader.skipped == {"/gelsight/image": 1, "/cam/wide/color": 1, "/robot/state": 1}
    assert "skipped a bad message on /gelsight/image" in caplog.text


def _copy_without_crcs(src, dst, chunked: bool = False):
    """The same messages without CRCs (and, unless ``chunked``, without chunks or compression), so that
    garbage reaches the message decoders and an unchecked summary is trusted."""
    writer = Writer(str(dst), use_chunking=chunked, chunk_size=1500,
                    compression=CompressionType.ZSTD if chunked else CompressionType.NONE, enable_crcs=False)
    writer.start()
    reader = LogReader(src)
    schema_ids, channel_ids = {}, {}
    for raw in reader.raw_messages():
        if raw.schema.name not in schema_ids:
            schema_ids[raw.schema.name] = writer.register_schema(raw.schema.name, raw.schema.encoding, raw.schema.data)
        if raw.topic not in channel_ids:
            channel_ids[raw.topic] = writer.register_channel(raw.topic, raw.schema.message_encoding,
                                                             schema_ids[raw.schema.name])
        writer.add_message(channel_ids[raw.topic], raw.log_time, raw.data, raw.publish_time)
    writer.finish()


def _mutate(data: bytes, rng) -> bytes:
    buf = bytearray(data)
    kind = rng.integers(0, 5)
    if kind == 0:                                         # flip a few bytes
        for pos in rng.integers(0, len(buf), rng.integers(1, 9)):
            buf[pos] ^= int(rng.integers(1, 256))
    elif kind == 1:                                       # truncate
        del buf[int(rng.integers(0, len(buf))):]
    elif kind == 2:                                       # insert random bytes
        pos = int(rng.integers(0, len(buf)))
        buf[pos:pos] = rng.integers(0, 256, int(rng.integers(1, 64)), dtype=np.uint8).tobytes()
    elif kind == 3:                                       # delete a span
        pos = int(rng.integers(0, len(buf)))
        del buf[pos:pos + int(rng.integers(1, 64))]
    else:                                                 # overwrite 8 bytes with an extreme length
        pos = int(rng.integers(0, max(1, len(buf) - 8)))
        extremes = [0, 1, 2**31, 2**63 - 1, 2**64 - 1]
        buf[pos:pos + 8] = extremes[int(rng.integers(0, len(extremes)))].to_bytes(8, "little")
    return bytes(buf)


def test_1000_random_mutations_raise_only_vtloc_errors(tmp_path, log_kit):
    rig = log_kit.tiny_rig()
    records = log_kit.make_records(rig, frames=2, seed=4)
    # tiny images: the point is the byte layout, not the pixels
    src = log_kit.write_log(tmp_path / "seed.mcap", records, rig=rig, color_encoding="jpeg", chunk_size=1500)
    flat, unchecked = tmp_path / "flat.mcap", tmp_path / "unchecked.mcap"
    _copy_without_crcs(src, flat)
    _copy_without_crcs(src, unchecked, chunked=True)
    seeds = [src.read_bytes(), flat.read_bytes(), unchecked.read_bytes()]
    rng = np.random.default_rng(12345)
    target = tmp_path / "mutant.mcap"
    outcomes = {"read": 0, "vtloc_error": 0}
    skipped_frames = 0
    logging.getLogger("vtloc").setLevel(logging.ERROR)   # thousands of expected warnings
    try:
        with deadline(120):
            for i in range(1000):
                target.write_bytes(_mutate(seeds[i % 3], rng))
                try:
                    reader = LogReader(target)
                    for _ in reader.records(estimates=True):
                        pass
                    reader.rig  # noqa: B018 - parsing the rig metadata is part of reading
                    outcomes["read"] += 1
                    skipped_frames += sum(reader.skipped.values())
                except VtlocError:
                    outcomes["vtloc_error"] += 1
    finally:
        logging.getLogger("vtloc").setLevel(logging.NOTSET)
    assert sum(outcomes.values()) == 1000
    assert outcomes["read"] > 500          # most mutations leave something readable
    assert skipped_frames > 0              # and garbage did reach the message decoders


def test_not_an_mcap_file_is_a_log_error(tmp_path):
    for name, content in [("empty.mcap", b""), ("text.mcap", b"hello world, not a log")]:
        (tmp_path / name).write_bytes(content)
        with pytest.raises(LogError, match="not an MCAP file"):
            LogReader(tmp_path / name)
    with pytest.raises(LogError, match="cannot open"):
        LogReader(tmp_path / "absent.mcap")


def test_reader_tolerates_a_stream_without_closing_magic(tmp_path, log_kit):
    rig = log_kit.tiny_rig()
    path = log_kit.write_log(tmp_path / "log.mcap", log_kit.make_records(rig, 2), rig=rig)
    data = path.read_bytes()
    (tmp_path / "nomagic.mcap").write_bytes(data[:-8])
    reader = LogReader(tmp_path / "nomagic.mcap")
    assert not reader.complete and len(list(reader.records())) == len(log_kit.make_records(rig, 2))


def test_images_that_disagree_with_the_rig_are_refused_on_write_and_skipped_on_read(tmp_path, log_kit):
    import json as _json

    from vtloc.frontends.core import typed_config
    from vtloc.fusion.log.writer import LogWriter

    rig = log_kit.tiny_rig()
    wrong = CameraFrame(5, "rgbd", np.zeros((10, 10, 3), np.uint8))
    with LogWriter(tmp_path / "w.mcap", rig=rig) as log, pytest.raises(LogError, match=r"10x10.*32x24"):
        log.write(wrong)
    # a log whose rig metadata (say, from another recorder) disagrees with its images
    meta = {"rig": {"name": rig.name, "config_json": _json.dumps(typed_config.to_dict(rig))}}
    path = tmp_path / "r.mcap"
    with LogWriter(path, metadata=meta, color_encoding="raw") as log:
        log.write(wrong)
        log.write(CameraFrame(6, "rgbd", np.zeros((24, 32, 3), np.uint8)))
    reader = LogReader(path)
    assert reader.rig == rig
    assert [r.stamp_ns for r in reader.records()] == [6] and reader.skipped == {"/cam/rgbd/color": 1}


def test_summary_and_full_scan_agree(chunked_log, tmp_path):
    path, _records, _chunks = chunked_log
    foreign = tmp_path / "foreign.mcap"
    _foreign_log(foreign, True, True, CompressionType.LZ4, True, True)
    for log in (path, foreign):
        fast, slow = LogReader(log), LogReader(log, use_summary=False)
        assert not fast._scanned and slow._scanned          # the fast path was really taken
        assert fast.topic_info() == slow.topic_info() and fast.metadata == slow.metadata
        assert list(fast._unit_starts) == list(slow._unit_starts) and fast.complete and slow.complete


def test_damaged_chunk_in_a_complete_log_is_skipped_and_reported(chunked_log, tmp_path, caplog, log_kit):
    path, _records, chunks = chunked_log
    data = bytearray(path.read_bytes())
    target = (chunks[1][0] + chunks[2][0]) // 2          # inside the third chunk's payload
    data[target] ^= 0xFF
    bad = tmp_path / "bad_chunk.mcap"
    bad.write_bytes(bytes(data))
    with caplog.at_level(logging.WARNING, logger="vtloc.fusion.log.reader"):
        reader = LogReader(bad)
        got = list(reader.records())
    assert reader.complete and "skipped" in caplog.text
    assert any("chunk at byte" in p for p in reader.problems)
    full = {log_kit.key(r): r for r in LogReader(path).records()}
    assert 0 < len(got) < len(full)
    for rec in got:
        log_kit.assert_same(full[log_kit.key(rec)], rec)
    scanned = LogReader(bad, use_summary=False)           # the full scan finds it before reading
    assert any("chunk at byte" in p for p in scanned.problems)


def test_color_frames_decode_on_first_use_and_a_late_failure_names_the_frame(tmp_path, log_kit):
    """Replayed color frames are decoded only when a frontend reads them. A JPEG whose header is intact
    but whose image data is missing passes the reader (its size is known); the first read of ``rgb``
    raises InputError naming the camera and stamp, and a heading on it comes back invalid with that
    reason instead of an exception."""
    import struct

    from vtloc.frontends.core.errors import InputError
    from vtloc.frontends.core.records import EncodedRGB
    from vtloc.fusion.pipeline.headings import compute_heading

    rig = log_kit.tiny_rig()
    cam = rig.camera("wide")
    rng = np.random.default_rng(3)
    images = [rng.integers(0, 256, (cam.height, cam.width, 3), dtype=np.uint8) for _ in range(2)]
    encoded = [cv2.imencode(".jpg", cv2.cvtColor(im, cv2.COLOR_RGB2BGR))[1].tobytes() for im in images]
    sof = encoded[1].index(b"\xff\xc0")
    headless = encoded[1][:sof + 2 + struct.unpack(">H", encoded[1][sof + 2:sof + 4])[0]]  # up to SOF only
    path = tmp_path / "late.mcap"
    writer = Writer(str(path))
    writer.start()
    cid = writer.register_schema("foxglove.CompressedImage", "protobuf",
                                 build_file_descriptor_set(CompressedImage).SerializeToString())
    color = writer.register_channel("/cam/wide/color", "protobuf", cid)
    for stamp, data in ((10, encoded[0]), (20, headless)):
        writer.add_message(color, stamp, CompressedImage(data=data, format="jpeg").SerializeToString(), stamp)
    writer.finish()

    reader = LogReader(path)
    good, bad = list(reader.records())
    assert reader.skipped == {}
    assert isinstance(good.__dict__["_rgb"], EncodedRGB) and good.shape == (cam.height, cam.width, 3)
    decoded = cv2.cvtColor(cv2.imdecode(np.frombuffer(encoded[0], np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(good.rgb, decoded)
    assert good.rgb is good.rgb                       # decoded once, then kept
    assert bad.shape == (cam.height, cam.width, 3)
    for _ in range(2):                                # the same clear error on every read
        with pytest.raises(InputError, match=r"camera wide color at 20: undecodable compressed image"):
            _ = bad.rgb
    heading = compute_heading(good, bad, cam, np.eye(4))
    assert not heading.valid and "undecodable compressed image" in heading.reason


def test_encoded_rgb_checks_the_decoded_size_against_its_header():
    from vtloc.frontends.core.errors import InputError
    from vtloc.frontends.core.records import EncodedRGB

    png = cv2.imencode(".png", np.zeros((4, 6, 3), np.uint8))[1].tobytes()
    with pytest.raises(InputError, match="decoded to 6x4, its header claims 8x4"):
        EncodedRGB(png, (4, 8), "camera x color").decode()
    with pytest.raises(InputError, match="claims 0x4 pixels"):
        EncodedRGB(png, (4, 0), "camera x color")
