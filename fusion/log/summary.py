"""The fast path for opening a complete log: read its summary section instead of scanning every chunk.

A finished MCAP file ends with a summary (schemas, channels, statistics, chunk and metadata indexes) and a
footer that points at it. When that summary is present, passes its CRC and accounts for every message,
``read_summary`` gives the reader what a full scan would (per-topic counts and time ranges, metadata,
chunk start times in file order) without decompressing anything. Anything else, from an unindexed file
to a damaged footer, returns None and the reader scans the file instead.
"""

from __future__ import annotations

import io
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, MessageIndex, Metadata, MetadataIndex, Schema, Statistics

from vtloc.fusion.log.stream import MAGIC, frames

_FOOTER_BYTES = 9 + 20        # opcode + length, then summary start, summary offset start, CRC


@dataclass
class Summary:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)              # channel id -> messages
    first_last: dict[int, tuple[int, int]] = field(default_factory=dict)
    chunk_starts: list[int] = field(default_factory=list)             # message start times, file order


def _read_at(f, offset: int, length: int, size: int) -> bytes:
    if offset < 0 or length < 0 or offset + length > size:
        raise ValueError(f"range {offset}+{length} lies outside the {size}-byte file")
    f.seek(offset)
    data = f.read(length)
    if len(data) != length:
        raise ValueError("short read")
    return data


def _record(opcode: int, body):
    stream = ReadDataStream(io.BytesIO(body))
    return {Opcode.SCHEMA: Schema.read, Opcode.CHANNEL: Channel.read, Opcode.STATISTICS: Statistics.read,
            Opcode.CHUNK_INDEX: ChunkIndex.read, Opcode.METADATA_INDEX: MetadataIndex.read,
            Opcode.METADATA: Metadata.read, Opcode.MESSAGE_INDEX: MessageIndex.read}.get(
        opcode, lambda _s: None)(stream)


def read_summary(path: str | Path) -> Summary | None:
    """The summary of a complete, indexed log, or None when the file must be scanned instead."""
    try:
        with open(path, "rb") as f:
            return _read(f, Path(path).stat().st_size)
    except Exception:  # any doubt about the summary means: scan the file, which reports the damage
        return None


def _read(f, size: int) -> Summary | None:
    if size < 8 + _FOOTER_BYTES + 8:
        return None
    tail = _read_at(f, size - 8 - _FOOTER_BYTES, _FOOTER_BYTES + 8, size)
    if tail[-8:] != MAGIC or tail[0] != Opcode.FOOTER:
        return None
    summary_start, summary_offset_start, summary_crc = struct.unpack_from("<QQI", tail, 9)
    footer_offset = size - 8 - _FOOTER_BYTES
    if summary_start == 0 or summary_start > footer_offset:
        return None
    body = _read_at(f, summary_start, footer_offset - summary_start, size)
    if summary_crc:
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start),
                         zlib.crc32(body))
        if crc != summary_crc:
            return None
    out = Summary()
    stats = None
    chunk_indexes: list[ChunkIndex] = []
    metadata_indexes: list[MetadataIndex] = []
    for opcode, rec_body in frames(body):
        rec = _record(opcode, rec_body)
        if isinstance(rec, Schema):
            out.schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            out.channels[rec.id] = rec
        elif isinstance(rec, Statistics):
            stats = rec
        elif isinstance(rec, ChunkIndex):
            chunk_indexes.append(rec)
        elif isinstance(rec, MetadataIndex):
            metadata_indexes.append(rec)
    if stats is None or (stats.message_count and not chunk_indexes) or len(chunk_indexes) != stats.chunk_count:
        return None                     # unchunked or partly indexed: the scan handles those
    if len(metadata_indexes) != stats.metadata_count:
        return None
    for index in metadata_indexes:
        data = _read_at(f, index.offset, index.length, size)
        for opcode, rec_body in frames(data):
            rec = _record(opcode, rec_body)
            if isinstance(rec, Metadata):
                out.metadata[rec.name] = dict(rec.metadata)
    chunk_indexes.sort(key=lambda c: c.chunk_start_offset)
    indexed = 0
    for chunk in chunk_indexes:
        out.chunk_starts.append(chunk.message_start_time)
        if not chunk.message_index_offsets:
            return None                 # no message indexes: per-topic times need the scan
        start = min(chunk.message_index_offsets.values())
        for opcode, rec_body in frames(_read_at(f, start, chunk.message_index_length, size)):
            rec = _record(opcode, rec_body)
            if isinstance(rec, MessageIndex) and rec.records:
                times = [t for t, _offset in rec.records]
                lo, hi = min(times), max(times)
                old = out.first_last.get(rec.channel_id)
                out.first_last[rec.channel_id] = (lo, hi) if old is None else (min(old[0], lo), max(old[1], hi))
                indexed += len(rec.records)
    if indexed != stats.message_count or sum(stats.channel_message_counts.values()) != stats.message_count:
        return None
    if any(cid not in out.channels for cid in stats.channel_message_counts):
        return None
    out.counts = dict(stats.channel_message_counts)
    return out
