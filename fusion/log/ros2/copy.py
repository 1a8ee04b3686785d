"""A bag's records as the vtloc messages a replay copies into its output, so that the output is a vtloc
log (Foxglove's layout for vtloc logs shows it, and ``vtloc replay`` reads it again).

Colour keeps its encoding: a compressed image keeps its JPEG or PNG bytes, a raw one stays raw, so a
replay of the output sees the same pixels as the replay of the bag.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator

from vtloc.fusion.log.codec import encode_record
from vtloc.fusion.log.reader import RawMessage


def copy_messages(records: Iterable, tee: Callable[[RawMessage], None] | None) -> Iterator:
    """Each record, after ``tee`` got its messages (log time = the record's stamp)."""
    for record in records:
        if tee is not None:
            stamp = record.stamp_ns
            for enc in encode_record(record, color_encoding="keep"):
                tee(RawMessage(enc.topic, enc.schema, stamp, stamp, 0, enc.data))
        yield record
