"""The JSON channels of vtloc logs as Foxglove reads them.

Foxglove turns a channel's JSON schema into datatypes with its own parser, and drops the whole topic when
that parser refuses the schema; it parses messages with JavaScript's ``JSON.parse``, where every number is
a double. ``foxglove_rejects`` restates that parser's rules (the open-source Foxglove Studio lineage's
``parseJsonSchema``): the root and every nested schema are objects; a property is a boolean, string
(plain or base64), number, integer, object, or an array whose items are one of those but never an array;
``oneOf`` only with numeric constants. Every message is then checked as JavaScript would see it: no
integer beyond 2^53 unless it is also given as a string, and the exact stamp recoverable.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from vtloc.fusion.log.decode import json_stamp
from vtloc.fusion.log.example import write_example_log
from vtloc.fusion.log.writer import LogWriter

_SCALARS = {"boolean", "number", "integer"}
_SAFE = 2 ** 53


def foxglove_rejects(schema: dict, where: str = "") -> list[str]:
    """Why Foxglove's JSON-schema parser would refuse ``schema`` (empty: it accepts it)."""
    if schema.get("type") != "object":
        return [f"{where or '<root>'}: expected type object, got {schema.get('type')!r}"]
    problems = []
    for name, field in (schema.get("properties") or {}).items():
        path = f"{where}.{name}" if where else name
        if isinstance(field.get("oneOf"), list):
            if not all(isinstance(alt.get("const"), (int, float)) for alt in field["oneOf"]):
                problems.append(f"{path}: oneOf alternatives must have number values")
            continue
        kind = field.get("type")
        if not isinstance(kind, (str, type(None))):
            problems.append(f"{path}: unsupported type {kind!r}")
        elif kind in _SCALARS:
            continue
        if kind == "string":
            if field.get("contentEncoding") not in (None, "base64"):
                problems.append(f"{path}: unsupported contentEncoding {field['contentEncoding']!r}")
        elif kind == "object":
            problems += foxglove_rejects(field, path)
        elif kind == "array":
            items = field.get("items") or {}
            item_kind = items.get("type")
            if not isinstance(item_kind, (str, type(None))):
                problems.append(f"{path}: unsupported type {item_kind!r} for array items")
            elif item_kind == "object":
                problems += foxglove_rejects(items, path)
            elif item_kind == "string" and items.get("contentEncoding") is not None:
                problems.append(f"{path}: contentEncoding on array items")
            elif item_kind not in _SCALARS | {"string"}:
                problems.append(f"{path}: unsupported type {item_kind!r} for array items")
        else:
            problems.append(f"{path}: unsupported type {kind!r}")
    return problems


def unsafe_integers(text: str) -> list[str]:
    """The integers in a JSON text that JavaScript's JSON.parse would round (beyond 2^53)."""
    found = []
    json.loads(text, parse_int=lambda s: found.append(s) if abs(int(s)) > _SAFE else None)
    return found


def strings_in(obj) -> set[str]:
    if isinstance(obj, dict):
        return set().union(*(strings_in(v) for v in obj.values())) if obj else set()
    if isinstance(obj, list):
        return set().union(*(strings_in(v) for v in obj)) if obj else set()
    return {obj} if isinstance(obj, str) else set()


def stamp_as_javascript_sees_it(text: str) -> int:
    """The stamp a JavaScript reader recovers exactly: sec and nsec, each a double that holds it exactly,
    joined in BigInt arithmetic (or a decimal string, where a message gives one)."""
    obj = json.loads(text, parse_int=float)          # every JSON number becomes a double, as in JavaScript
    if isinstance(obj.get("stamp_ns"), str):
        return int(obj["stamp_ns"])
    sec, nsec = obj["stamp"]["sec"], obj["stamp"]["nsec"]
    assert sec == int(sec) and nsec == int(nsec) and max(sec, nsec) <= _SAFE and nsec < 1e9
    return int(sec) * 1_000_000_000 + int(nsec)


def json_channels(path) -> dict[str, tuple[dict, list[bytes]]]:
    """topic -> (parsed schema, message payloads) for every JSON channel of an MCAP file."""
    out: dict[str, tuple[dict, list[bytes]]] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding == "json":
                entry = out.setdefault(channel.topic, (json.loads(schema.data), []))
                entry[1].append(bytes(message.data))
    return out


@pytest.fixture(scope="module")
def logs(tmp_path_factory, log_kit):
    """The example log, and a log of every record type with estimates written as a replay writes them."""
    tmp = tmp_path_factory.mktemp("foxglove_json")
    example = write_example_log(tmp / "example.mcap")
    rig = log_kit.tiny_rig()
    records = log_kit.make_records(rig, frames=3)
    estimates = tmp / "estimates.mcap"
    with LogWriter(estimates, rig=rig) as writer:
        for rec in records:
            writer.write(rec)
        cov = np.diag([1e-4, 2e-4, 3e-4, 1e-6, 2e-6, 3e-6])
        writer.write_estimate(records[-1].stamp_ns + 1, log_kit.random_pose(np.random.default_rng(1)), cov,
                              {"final": True, "mode": "fused"})
    return {"example": example, "estimates": estimates}


@pytest.mark.parametrize("which", ["example", "estimates"])
def test_every_json_schema_passes_foxglove_and_every_stamp_survives_javascript(logs, which):
    channels = json_channels(logs[which])
    assert {"/robot/state", "/truth/state"} <= set(channels)
    if which == "estimates":
        assert "/estimate/diagnostics" in channels
    for topic, (schema, payloads) in channels.items():
        assert foxglove_rejects(schema) == [], topic
        for data in payloads:
            text = data.decode()
            big = unsafe_integers(text)
            assert not big or set(big) <= strings_in(json.loads(text)), (topic, big)
            assert stamp_as_javascript_sees_it(text) == json_stamp(json.loads(text)), topic


def test_the_rules_catch_what_foxglove_rejects():
    nested = {"type": "object", "properties": {"T": {"type": "array", "items": {"type": "array",
                                                                                  "items": {"type": "number"}}}}}
    assert foxglove_rejects(nested) == ["T: unsupported type 'array' for array items"]
    assert foxglove_rejects({"type": "object", "properties": {"x": {"type": ["number", "null"]}}})
    assert foxglove_rejects({"type": "object", "properties": {"x": {"description": "no type"}}})
    assert unsafe_integers('{"stamp_ns": 1767225600000000001, "n": 3}') == ["1767225600000000001"]


def test_old_logs_with_nested_matrices_and_integer_stamps_still_read():
    from vtloc.fusion.log.decode import decode

    old = json.dumps({"stamp_ns": 1767225600000000001, "world_T_hand": np.eye(4).tolist(),
                      "joints_rad": [0.0] * 6}).encode()
    state = decode("robot_state", None, "vtloc.RobotState", old, 0)
    assert state.stamp_ns == 1767225600000000001 and np.array_equal(state.world_T_hand, np.eye(4))


def test_a_copy_of_an_older_log_has_todays_json(tmp_path):
    """A replay copies its input: an older log's nested matrices and integer stamps come out in today's
    form, with the same values."""
    from mcap.writer import Writer

    from vtloc.fusion.log.reader import LogReader

    old = tmp_path / "old.mcap"
    stamp = 1_767_225_600_123_456_789
    T = np.arange(16, dtype=float).reshape(4, 4)
    T[3] = [0, 0, 0, 1]
    with open(old, "wb") as f:
        w = Writer(f)
        w.start()
        schema = {"title": "vtloc.RobotState", "type": "object", "properties": {
            "stamp_ns": {"type": "integer"}, "world_T_hand": {"type": "array", "items": {
                "type": "array", "items": {"type": "number"}}}, "joints_rad": {"type": "array",
                                                                               "items": {"type": "number"}}}}
        sid = w.register_schema("vtloc.RobotState", "jsonschema", json.dumps(schema).encode())
        cid = w.register_channel("/robot/state", "json", sid)
        w.add_message(cid, stamp, json.dumps({"stamp_ns": stamp, "world_T_hand": T.tolist(),
                                              "joints_rad": [0.1] * 6}).encode(), stamp)
        w.finish()
    copy = tmp_path / "copy.mcap"
    with LogWriter(copy) as writer:
        writer.copy_from(LogReader(old))
    schema, payloads = json_channels(copy)["/robot/state"]
    assert foxglove_rejects(schema) == [] and unsafe_integers(payloads[0].decode()) == []
    (state,) = list(LogReader(copy).records())
    assert state.stamp_ns == stamp and np.array_equal(state.world_T_hand, T)
    assert np.array_equal(state.joints_rad, [0.1] * 6)
