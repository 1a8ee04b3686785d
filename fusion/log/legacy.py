"""Older vtloc logs copied forward: their JSON messages rewritten in today's form.

Logs written before the JSON followed Foxglove's parser hold nested matrices (which it rejects, dropping
the topic) and stamps as integers beyond 2^53 (which JavaScript rounds). A replay copies its input's
messages into its output; ``upgrade`` rewrites those three JSON topics' messages on the way, with the same
values (matrices flattened row-major, ``stamp_ns`` split into ``{"sec", "nsec"}``), so the output opens
whole in Foxglove. Anything it does not recognize passes unchanged.
"""

from __future__ import annotations

import json

from vtloc.fusion.log.codec import ROBOT_STATE_SCHEMA, TRUTH_SCHEMA, SchemaDef, stamp_fields
from vtloc.fusion.log.estimates import ESTIMATE_SCHEMA

_CURRENT = {s.name: s for s in (ROBOT_STATE_SCHEMA, TRUTH_SCHEMA, ESTIMATE_SCHEMA)}
_MATRICES = ("world_T_hand", "world_T_obj", "covariance")


def upgrade(schema: SchemaDef, data: bytes) -> tuple[SchemaDef, bytes]:
    """Today's schema and message for an older vtloc JSON message; anything else as it is."""
    current = _CURRENT.get(schema.name)
    if current is None or schema.message_encoding != "json" or schema.data == current.data:
        return schema, data
    try:
        obj = json.loads(data)
    except (ValueError, UnicodeDecodeError):
        return schema, data                  # the reader skips it; the copy keeps it as it was
    if not isinstance(obj, dict):
        return schema, data
    for key in _MATRICES:
        value = obj.get(key)
        if isinstance(value, list) and value and all(isinstance(row, list) for row in value):
            obj[key] = [v for row in value for v in row]
    stamp = obj.get("stamp_ns")
    if isinstance(stamp, int) and not isinstance(stamp, bool) and stamp >= 0:
        del obj["stamp_ns"]
        obj = {**stamp_fields(stamp), **obj}
    return current, json.dumps(obj, allow_nan=False).encode()
