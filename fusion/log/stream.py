"""A guarded, non-seeking MCAP record stream: the reader's lowest layer.

mcap 1.6's seeking reader returns nothing on a truncated file, and its stream reader raises whatever
the bytes provoke (``struct.error``, ``EndOfFile``, zstd errors, ``MemoryError`` on a garbage length).
This module frames every record by its length prefix first, so one bad record or chunk is skipped and
the stream goes on, and a file that ends early stops cleanly. Chunks are decompressed with a bounded
output size and CRC-checked, and parsed whole before any of their messages is yielded, so a message
that comes out of here was stored intact. Everything is reported as ``Event``s, never raised, except a
file that is not MCAP at all (``LogError``).
"""

from __future__ import annotations

import enum
import io
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema

from vtloc.frontends.core.errors import LogError

MAGIC = bytes([137, 77, 67, 65, 80, 48, 13, 10])
_MESSAGE_PREFIX = 22                     # channel id, sequence, log time, publish time
MAX_CHUNK_BYTES = 1 << 30                # a decompressed chunk larger than this is treated as corrupt
_PIECE = 1 << 20


class EventKind(enum.Enum):
    """What an ``Event`` is: a record (``SCHEMA``, ``CHANNEL``, ``METADATA``, ``MESSAGE``), the start of a
    chunk or loose message (``UNIT``), a skipped record or chunk (``PROBLEM``), or the end (``END``)."""

    SCHEMA = "schema"
    CHANNEL = "channel"
    METADATA = "metadata"
    MESSAGE = "message"
    UNIT = "unit"
    PROBLEM = "problem"
    END = "end"


@dataclass
class Event:
    """One thing found in the stream.

    For a record, ``record`` holds the mcap record (a message's ``data`` is a memoryview into its chunk)
    and ``unit`` numbers the chunk, or the loose message, that it came from, in file order. A ``UNIT``
    carries ``start_ns``/``end_ns``; a ``PROBLEM`` is described in ``text``; at the ``END``, ``complete``
    says whether the footer and closing magic were found, and ``text`` why not.
    """

    kind: EventKind
    record: object = None
    unit: int = -1
    start_ns: int = 0
    end_ns: int = 0
    text: str = ""
    complete: bool = False


def _decompress(chunk: Chunk) -> bytes:
    size = chunk.uncompressed_size
    if size > MAX_CHUNK_BYTES:
        raise ValueError(f"claims {size} uncompressed bytes")
    if chunk.compression == "":
        data = chunk.data
    elif chunk.compression == "zstd":
        import zstandard

        try:
            declared = zstandard.frame_content_size(chunk.data)
        except zstandard.ZstdError:
            declared = -1
        if declared == size:          # the usual case: one frame that states its size, decoded in one go
            data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=size)
            return _checked(chunk, data)
        reader = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(chunk.data), read_across_frames=True)
        pieces, total = [], 0
        while total <= size:                # read one byte past the claim to catch a longer payload
            piece = reader.read(min(_PIECE, size + 1 - total))
            if not piece:
                break
            pieces.append(piece)
            total += len(piece)
        data = b"".join(pieces)
    elif chunk.compression == "lz4":
        import lz4.frame

        data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=size + 1)
    else:
        raise ValueError(f"unsupported compression {chunk.compression!r}")
    return _checked(chunk, data)


def _checked(chunk: Chunk, data: bytes) -> bytes:
    size = chunk.uncompressed_size
    if len(data) != size:
        raise ValueError(f"holds {len(data)} bytes where its header says {size}")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("fails its CRC check")
    return data


def frames(buf: bytes) -> Iterator[tuple[int, memoryview]]:
    """(opcode, body) for each record in a byte buffer; ValueError when a length runs past the end.

    Bodies are memoryviews into the buffer, so framing copies nothing.
    """
    view = memoryview(buf)
    pos, end = 0, len(buf)
    while pos < end:
        if end - pos < 9:
            raise ValueError(f"{end - pos} stray bytes at its end")
        opcode, length = struct.unpack_from("<BQ", buf, pos)
        pos += 9
        if length > end - pos:
            raise ValueError(f"a record of {length} bytes runs past its end")
        yield opcode, view[pos:pos + length]
        pos += length


def _parse(opcode: int, body):
    """An mcap record from its body (bytes or memoryview), or None for records the reader does not use."""
    if opcode == Opcode.MESSAGE:
        if len(body) < _MESSAGE_PREFIX:
            raise ValueError(f"message record of {len(body)} bytes is too short")
        channel_id, sequence, log_time, publish_time = struct.unpack_from("<HIQQ", body, 0)
        # data stays a view into the chunk: the scan never copies payloads, the reader copies what it keeps
        return Message(channel_id=channel_id, log_time=log_time, data=body[_MESSAGE_PREFIX:],
                       publish_time=publish_time, sequence=sequence)
    if opcode not in _PARSED:
        return None
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.CHANNEL:
        return Channel.read(stream)
    if opcode == Opcode.SCHEMA:
        return Schema.read(stream)
    if opcode == Opcode.METADATA:
        return Metadata.read(stream)
    if opcode == Opcode.CHUNK:
        return Chunk.read(stream)
    if opcode == Opcode.FOOTER:
        return Footer.read(stream)
    return None


_KINDS = {Schema: EventKind.SCHEMA, Channel: EventKind.CHANNEL, Metadata: EventKind.METADATA,
          Message: EventKind.MESSAGE}
_PARSED = {Opcode.CHANNEL, Opcode.SCHEMA, Opcode.METADATA, Opcode.CHUNK, Opcode.FOOTER}


def _chunk_events(chunk: Chunk, unit: int, offset: int) -> list[Event]:
    # the unit event comes first even for a damaged chunk, so units keep their file-order numbers
    events = [Event(EventKind.UNIT, unit=unit, start_ns=chunk.message_start_time, end_ns=chunk.message_end_time)]
    try:
        data = _decompress(chunk)
        for opcode, body in frames(data):
            rec = _parse(opcode, body)
            if type(rec) in _KINDS:
                events.append(Event(_KINDS[type(rec)], rec, unit=unit))
        return events
    except Exception as exc:  # any failure inside a chunk discards exactly that chunk
        why = f"it {exc}" if isinstance(exc, ValueError) else f"{type(exc).__name__}: {exc}"
        return [events[0], Event(EventKind.PROBLEM, text=f"chunk at byte {offset} skipped: {why}")]


def iter_events(path: str | Path) -> Iterator[Event]:
    """Every schema, channel, metadata and message record of an MCAP file in file order, plus problems.

    Raises ``LogError`` only when the file cannot be opened or does not start with the MCAP magic.
    """
    path = Path(path)
    try:
        f = open(path, "rb")  # closed in the finally below, also when the caller stops early
    except OSError as exc:
        raise LogError(f"{path}: cannot open log: {exc.strerror or exc}") from exc
    try:
        size = path.stat().st_size
        if f.read(8) != MAGIC:
            raise LogError(f"{path}: not an MCAP file (it does not start with the MCAP magic bytes)")
        unit = 0
        while True:
            offset = f.tell()
            head = f.read(9)
            if len(head) == 0:
                yield Event(EventKind.END, text=f"the file ends at byte {offset} without a footer")
                return
            if len(head) < 9:
                yield Event(EventKind.END, text=f"the file ends inside a record header at byte {offset}")
                return
            opcode, length = struct.unpack("<BQ", head)
            if length > size - offset - 9:
                yield Event(EventKind.END, text=f"a record at byte {offset} claims {length} bytes, past the end "
                                        f"of the file ({size} bytes): truncated or corrupt")
                return
            body = f.read(length)
            try:
                rec = _parse(opcode, body)
            except Exception as exc:  # a corrupt record body: framing is intact, so skip just this record
                yield Event(EventKind.PROBLEM, text=f"record (opcode {opcode:#x}) at byte {offset} skipped: "
                                            f"{type(exc).__name__}: {exc}")
                continue
            if isinstance(rec, Chunk):
                yield from _chunk_events(rec, unit, offset)
                unit += 1
            elif isinstance(rec, Message):
                yield Event(EventKind.UNIT, unit=unit, start_ns=rec.log_time, end_ns=rec.log_time)
                yield Event(EventKind.MESSAGE, rec, unit=unit)
                unit += 1
            elif isinstance(rec, Footer):
                complete = f.read(8) == MAGIC
                yield Event(EventKind.END, complete=complete,
                            text="" if complete else "the footer is not followed by the closing magic")
                return
            elif rec is not None:
                yield Event(_KINDS[type(rec)], rec)
    finally:
        f.close()
