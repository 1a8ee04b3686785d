"""Log fuzzing: 300 seeded mutants of a small log through ``vtloc inspect`` and ``vtloc replay``.

Half the mutants damage bytes (bit flips anywhere, in the metadata, in an uncompressed log without CRCs
where they reach the decoders, truncation, zeroed and repeated ranges); half rewrite the log with one
damaged value: a JSON field, an image header, a metadata entry, a topic, a schema, a log time. Every run
must end in exit 0 or 1 with no traceback and no internal error, within a bound (no hang); every output
is complete or marked partial, no temporary file is left, and the input's sha256 is unchanged.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import random
import signal

import numpy as np
import pytest
import trimesh
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.writer import CompressionType, Writer

from vtloc.fusion.cli.main import main
from vtloc.fusion.estimator.config import EstimatorConfig
from vtloc.fusion.log.reader import LogReader
from vtloc.fusion.log.writer import LogWriter
from vtloc.fusion.pipeline.settings import PipelineSettings

pytestmark = pytest.mark.reliability

MUTANTS, BATCH = 300, 15
CALL_LIMIT_S = 60          # a run that takes longer is a hang (each takes well under a second)


@pytest.fixture(scope="module")
def base(tmp_path_factory, log_kit):
    """The small log every mutant starts from (tiny images, all record types, session settings recorded),
    its raw messages and metadata, and its bytes in the two layouts mutated byte-wise."""
    folder = tmp_path_factory.mktemp("fuzz_base")
    rig = log_kit.tiny_rig()
    settings = PipelineSettings(touch=False)         # the tiny GelSight has no calibration of its size
    box = trimesh.creation.box((0.04, 0.03, 0.02))   # a 12-face object keeps each replay to a fraction of a second
    box.apply_translation((0.0, 0.0, 0.01))
    box.export(folder / "box.stl")
    metadata = {"object": {"name": "box", "path": str(folder / "box.stl")},
                "vtloc_session": {"estimator_config": json.dumps(dataclasses.asdict(EstimatorConfig())),
                                  "pipeline_settings": json.dumps(dataclasses.asdict(settings))}}
    path = folder / "base.mcap"
    with LogWriter(path, rig=rig, metadata=metadata, chunk_size=16 << 10) as writer:
        for record in log_kit.make_records(rig, 6):
            writer.write(record)
        writer.write_estimate(1_700_000_000_300_000_000, log_kit.random_pose(np.random.default_rng(1)),
                              np.eye(6) * 1e-4, {"keyframes": 3})
    reader = LogReader(path)
    raw = list(reader.raw_messages())
    plain = _rewrite(raw, reader.metadata)
    return {"zstd": path.read_bytes(), "plain": plain, "raw": raw, "metadata": reader.metadata}


def _rewrite(raw, metadata: dict, chunked: bool = True) -> bytes:
    """The messages and metadata as an MCAP file without compression or CRCs (a foreign recorder's layout,
    and one where flipped bits reach the message decoders)."""
    buf = io.BytesIO()
    w = Writer(buf, chunk_size=8 << 10, compression=CompressionType.NONE, enable_crcs=False,
               use_chunking=chunked)
    w.start(profile="", library="fuzz")
    schemas, channels = {}, {}
    for m in raw:
        key = (m.schema.name, m.schema.encoding, m.schema.data)
        if key not in schemas:
            schemas[key] = w.register_schema(m.schema.name, m.schema.encoding, m.schema.data) if m.schema.name else 0
        if m.topic not in channels:
            channels[m.topic] = w.register_channel(m.topic, m.schema.message_encoding, schemas[key])
        w.add_message(channels[m.topic], m.log_time, m.data, m.publish_time, m.sequence)
    for name, entries in metadata.items():
        w.add_metadata(name, entries)
    w.finish()
    return buf.getvalue()


# ------------------------------------------------------------------------------------------- mutations
def _flip(data: bytes, rng: random.Random, region: tuple[int, int] | None = None) -> bytes:
    b = bytearray(data)
    lo, hi = region or (8, len(b))
    for _ in range(rng.randint(1, 6)):
        b[rng.randrange(lo, hi)] ^= 1 << rng.randrange(8)
    return bytes(b)


def _metadata_region(data: bytes) -> tuple[int, int]:
    i = data.find(b"estimator_config")
    return (i, min(len(data), i + 1500)) if i >= 0 else (8, len(data))


BAD_JSON_VALUES = [2 ** 70, -5, "abc", 1.5, None, float("nan"), [1, 2], {"a": 1}, True, 1e308]
BAD_TEXT = ["", "{", "[]", "null", "NaN", '{"play_deg": "x"}', '{"keyframe_travel_m": 1e999}',
            '{"keyframe_travel_m": NaN}', '{"touch": "maybe"}', '{"heading_every_m": -1}', "[" * 5000,
            '{"play_pivot_hand_m": [1, 2]}', '{"paper_levels": "abc"}', "\u00ff\u0000"]


def _json_edit(raw, rng: random.Random):
    jsons = [i for i, m in enumerate(raw) if m.schema.message_encoding == "json"]
    i = rng.choice(jsons)
    obj = json.loads(raw[i].data)
    choice = rng.randrange(4)
    if choice == 0:
        obj[rng.choice(sorted(obj))] = rng.choice(BAD_JSON_VALUES)
    elif choice == 1:
        key = rng.choice(sorted(obj))
        obj.pop(key)
    elif choice == 2:
        key = rng.choice([k for k in obj if isinstance(obj[k], list)] or sorted(obj))
        obj[key] = [[float("nan")] * 4] * 4 if rng.random() < 0.5 else [[1, 2, 3]]
    else:
        data = rng.choice([b"[]", b"nul", b"[" * 3000 + b"]" * 3000, b"\xff\xfe", b'{"stamp_ns": 1e400}'])
        return _replace(raw, i, data)
    return _replace(raw, i, json.dumps(obj).encode())


def _image_edit(raw, rng: random.Random):
    images = [i for i, m in enumerate(raw) if m.schema.name in ("foxglove.RawImage", "foxglove.CompressedImage")]
    i = rng.choice(images)
    if raw[i].schema.name == "foxglove.RawImage":
        msg = RawImage()
        msg.ParseFromString(raw[i].data)
        field = rng.choice(["width", "height", "step", "encoding", "data", "timestamp"])
        if field in ("width", "height", "step"):
            setattr(msg, field, rng.choice([0, 1, 7, 100_000, 2 ** 31 - 1]))
        elif field == "encoding":
            msg.encoding = rng.choice(["", "rgb16", "mono8", "32FC3", "bgr8"])
        elif field == "data":
            msg.data = msg.data[: rng.randrange(len(msg.data) + 1)]
        else:
            msg.timestamp.seconds = rng.choice([2 ** 62, -1, 0])
    else:
        msg = CompressedImage()
        msg.ParseFromString(raw[i].data)
        png_bomb = b"\x89PNG\r\n\x1a\n" + b"\x00\x00\x00\rIHDR" + (60000).to_bytes(4, "big") * 2 + b"\x08\x02\x00\x00"
        msg.data = rng.choice([b"", b"\xff\xd8\xff", png_bomb, bytes(rng.randrange(256) for _ in range(300)),
                               msg.data[: len(msg.data) // 2]])
        msg.format = rng.choice(["jpeg", "png", "", "webp"])
    return _replace(raw, i, msg.SerializeToString())


def _replace(raw, i, data: bytes):
    out = list(raw)
    out[i] = dataclasses.replace(raw[i], data=data)
    return out


def _metadata_edit(metadata: dict, rng: random.Random) -> dict:
    meta = {k: dict(v) for k, v in metadata.items()}
    choice = rng.randrange(6)
    if choice == 0:
        meta["vtloc_session"][rng.choice(["estimator_config", "pipeline_settings"])] = rng.choice(BAD_TEXT)
    elif choice == 1:
        rig = json.loads(meta["rig"]["config_json"])
        target = rng.choice([rig["cameras"][0], rig["gelsight"], rig["safety"]])
        key = rng.choice(sorted(target))
        target[key] = rng.choice([float("nan"), -1, "x", None, [], 1e308])
        meta["rig"]["config_json"] = json.dumps(rig)
    elif choice == 2:
        meta["rig"]["config_json"] = rng.choice(BAD_TEXT)
    elif choice == 3:
        meta["object"][rng.choice(["name", "path"])] = rng.choice(["", "no_such_object", "ycb:nope",
                                                                  "../../etc/passwd", "x" * 5000, "/dev/null"])
    elif choice == 4:
        meta["sim"] = {"scenario_config": rng.choice([*BAD_TEXT, '{"play": {"play_deg": "x"}}',
                                                      '{"play": {"play_deg": 1e999}}', '{"play": 3}'])}
    else:
        meta.pop(rng.choice(sorted(meta)))
    return meta


def _layout_edit(raw, rng: random.Random):
    out = list(raw)
    i = rng.randrange(len(out))
    choice = rng.randrange(5)
    if choice == 0:
        out[i] = dataclasses.replace(out[i], log_time=rng.choice([2 ** 63 + 5, 2 ** 64 - 1, 0, 2 ** 62]))
    elif choice == 1:
        out[i] = dataclasses.replace(out[i], topic=rng.choice(["/robot/state", "/cam/rgbd/color", "/x", ""]))
    elif choice == 2:
        out[i] = dataclasses.replace(out[i], schema=dataclasses.replace(out[i].schema, name="foxglove.Unknown"))
    elif choice == 3:
        enc = "json" if out[i].schema.message_encoding == "protobuf" else "protobuf"
        out[i] = dataclasses.replace(out[i], schema=dataclasses.replace(out[i].schema, message_encoding=enc))
    else:
        rng.shuffle(out)
    return out


def mutant(base: dict, k: int) -> tuple[str, bytes]:
    """Mutant ``k`` (seeded by k): what was done, and the file's bytes."""
    rng = random.Random(1000 + k)
    op = rng.choice(["flip", "flip_meta", "flip_plain", "truncate", "zero", "repeat",
                     "json", "image", "metadata", "layout", "unchunked"])
    zstd, plain = base["zstd"], base["plain"]
    if op == "flip":
        return op, _flip(zstd, rng)
    if op == "flip_meta":
        return op, _flip(zstd, rng, _metadata_region(zstd))
    if op == "flip_plain":
        return op, _flip(plain, rng)
    if op == "truncate":
        data = rng.choice([zstd, plain])
        return op, data[: rng.randrange(len(data))]
    if op == "zero":
        b = bytearray(rng.choice([zstd, plain]))
        at = rng.randrange(len(b))
        n = min(rng.randint(1, 4000), len(b) - at)
        b[at:at + n] = bytes(n)
        return op, bytes(b)
    if op == "repeat":
        data = rng.choice([zstd, plain])
        at, n = rng.randrange(8, len(data)), rng.randint(1, 3000)
        return op, data[:at] + data[at:at + n] + data[at:]
    if op == "json":
        return op, _rewrite(_json_edit(base["raw"], rng), base["metadata"])
    if op == "image":
        return op, _rewrite(_image_edit(base["raw"], rng), base["metadata"])
    if op == "metadata":
        return op, _rewrite(base["raw"], _metadata_edit(base["metadata"], rng))
    if op == "layout":
        return op, _rewrite(_layout_edit(base["raw"], rng), base["metadata"])
    return op, _rewrite(base["raw"], base["metadata"], chunked=False)


# ------------------------------------------------------------------------------------------- the runs
class _Hang(Exception):
    pass


@contextlib.contextmanager
def _bounded(seconds: int):
    def on_alarm(_signum, _frame):
        raise _Hang(f"no result within {seconds} s")

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def _run(capsys, argv: list[str]) -> tuple[int, str]:
    with _bounded(CALL_LIMIT_S):
        code = main(argv)
    return code, capsys.readouterr().err


def _check(what: str, code: int, err: str) -> None:
    assert code in (0, 1), (what, code, err[-2000:])
    assert "Traceback" not in err and "internal error" not in err, (what, err[-2000:])
    assert all(line.startswith("vtloc: ") for line in err.splitlines() if line.strip()), (what, err[-2000:])


@pytest.mark.parametrize("batch", range(MUTANTS // BATCH))
def test_mutated_logs_never_crash_inspect_or_replay(batch, base, tmp_path, capsys):
    outcomes = {"inspect_ok": 0, "replay_ok": 0, "replay_refused": 0}
    for k in range(batch * BATCH, (batch + 1) * BATCH):
        op, data = mutant(base, k)
        path = tmp_path / f"m{k}.mcap"
        path.write_bytes(data)
        digest = hashlib.sha256(data).hexdigest()
        code, err = _run(capsys, ["inspect", str(path), "--json", str(tmp_path / f"m{k}.json")])
        _check(f"inspect mutant {k} ({op})", code, err)
        outcomes["inspect_ok"] += code == 0
        out = tmp_path / f"o{k}.mcap"
        code, err = _run(capsys, ["replay", str(path), "--out", str(out), "--modes", "fused",
                                  "--heading-workers", "1"])
        _check(f"replay mutant {k} ({op})", code, err)
        if code == 0:
            outcomes["replay_ok"] += 1
            written = LogReader(out)
            assert written.complete and written.partial is None, (k, op, written.problems)
        else:
            outcomes["replay_refused"] += 1
            assert not out.exists(), (k, op, err)          # a failed replay leaves no output at all
        assert hashlib.sha256(path.read_bytes()).hexdigest() == digest, (k, op)
    leftovers = sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("."))
    assert leftovers == [], leftovers                       # no temporary or lock file stays behind
    print(f"\nbatch {batch}: {outcomes}")
    assert outcomes["inspect_ok"] > 0 and outcomes["replay_ok"] > 0   # the mutants exercise the success path too


def test_the_unmutated_log_replays_to_a_complete_output(base, tmp_path, capsys):
    path = tmp_path / "base.mcap"
    path.write_bytes(base["zstd"])
    code, err = _run(capsys, ["replay", str(path), "--out", str(tmp_path / "o.mcap"), "--modes", "fused"])
    assert code == 0, err
    assert LogReader(tmp_path / "o.mcap").complete and "error" not in err
