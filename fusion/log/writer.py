"""The MCAP recorder: records and estimates → a chunked, zstd-compressed log that Foxglove opens as is.

``LogWriter`` writes metadata (vtloc version, rig config, object reference) on open, the rig's camera
calibrations and static transforms with the first record, and then one or more messages per record
(``codec``). It flushes the open chunk to disk every ``flush_interval_s`` seconds or
``flush_every_records`` records, from a background thread too when no records come, so a crash loses at
most that much; and it finishes the file (index and footer) on every way out: ``close()``, the context
manager, garbage collection and interpreter exit (a process killed by a signal it does not handle
keeps what was flushed).
"""

from __future__ import annotations

import hashlib
import json
import logging
import threading
import time
import weakref
from datetime import datetime, timezone
from importlib import metadata as importlib_metadata
from pathlib import Path

from mcap.writer import CompressionType, Writer

from vtloc.frontends.core import typed_config
from vtloc.frontends.core.errors import LogError
from vtloc.frontends.core.records import CameraFrame, GelSightFrame
from vtloc.frontends.core.rig import RigConfig
from vtloc.fusion.log import codec, estimates, legacy, topics
from vtloc.fusion.log.codec import Encoded, SchemaDef

log = logging.getLogger(__name__)

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


def vtloc_version() -> str:
    try:
        return importlib_metadata.version("vtloc")
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


def object_metadata(name: str, path: str | Path | None = None) -> dict[str, str]:
    """The ``object`` metadata entry: the object's name and, for a mesh file, its path and sha256."""
    entry = {"name": str(name)}
    if path is not None:
        p = Path(path)
        try:
            digest = hashlib.sha256(p.read_bytes()).hexdigest()
        except OSError as exc:
            raise LogError(f"object mesh {p}: cannot read it to hash it: {exc.strerror or exc}") from exc
        entry.update(path=str(p), sha256=digest)
    return entry


def _flush_loop(writer_ref: weakref.ref, stop: threading.Event, interval_s: float) -> None:
    """Background flusher: records written just before the session goes quiet reach the disk too."""
    while not stop.wait(interval_s):
        writer = writer_ref()
        if writer is None:
            return
        writer._flush_if_due()
        del writer                      # hold no reference while waiting, so the writer can be collected


def _finish_quietly(mcap: Writer, stream, path: Path, stop: threading.Event) -> None:
    """Last-resort close from the finalizer: finish the file so it has an index, never raise at exit."""
    stop.set()
    try:
        mcap.finish()
    except Exception as exc:  # at interpreter exit a failure can only be logged
        log.error("%s: could not finish the log: %s", path, exc)
    finally:
        stream.close()


class LogWriter:
    """Write a vtloc log. Use as a context manager, or call ``close()``.

    ``metadata`` maps metadata names to dicts (values that are not strings are stored as JSON), for
    example ``{"object": object_metadata("bolt", mesh_path), "scenario": {...}}``.
    """

    def __init__(self, path: str | Path, rig: RigConfig | None = None, metadata: dict | None = None,
                 color_encoding: str = "jpeg", *, jpeg_quality: int = 95, compression: str = "zstd",
                 chunk_size: int = 1 << 20, flush_interval_s: float = 1.0, flush_every_records: int = 1000,
                 background_flush: bool = True):
        if color_encoding not in ("jpeg", "raw"):
            raise LogError(f"color_encoding must be 'jpeg' or 'raw', got {color_encoding!r}")
        if compression not in _COMPRESSION:
            raise LogError(f"compression must be one of {sorted(_COMPRESSION)}, got {compression!r}")
        self.path = Path(path)
        self.rig = rig
        self.color_encoding = color_encoding
        self.jpeg_quality = int(jpeg_quality)
        self.flush_interval_s = float(flush_interval_s)
        self.flush_every_records = int(flush_every_records)
        try:
            self._stream = open(self.path, "wb")  # closed by close() or the finalizer
        except OSError as exc:
            raise LogError(f"{self.path}: cannot create log: {exc.strerror or exc}") from exc
        # The writer never closes a chunk by itself (chunk_size is effectively infinite): LogWriter closes
        # chunks between records, so a truncated file never holds half a record (color without its depth).
        self._mcap = Writer(self._stream, chunk_size=1 << 62, compression=_COMPRESSION[compression])
        self.chunk_size = int(chunk_size)
        self._mcap.start(profile="", library=f"vtloc/{vtloc_version()}")
        self._stop = threading.Event()
        self._finalizer = weakref.finalize(self, _finish_quietly, self._mcap, self._stream, self.path, self._stop)
        self._lock = threading.Lock()
        self._schema_ids: dict[SchemaDef, int] = {}
        self._channel_ids: dict[str, tuple[int, SchemaDef]] = {}
        self._metadata_names: set[str] = set()
        self._static_written = False
        self._since_flush = 0
        self._bytes_since_flush = 0
        self._last_flush = time.monotonic()
        self.messages_written = 0
        self._write_metadata(metadata or {})
        self._stream.flush()            # a session that dies at once still leaves a readable, empty log
        if background_flush and self.flush_interval_s > 0:
            threading.Thread(target=_flush_loop, args=(weakref.ref(self), self._stop, self.flush_interval_s),
                             name=f"LogWriter flush {self.path.name}", daemon=True).start()

    # ------------------------------------------------------------ metadata and statics

    def _add_metadata(self, name: str, entries: dict) -> None:
        data = {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in entries.items()}
        self._mcap.add_metadata(name, data)
        self._metadata_names.add(name)

    def _write_metadata(self, user: dict) -> None:
        self._add_metadata("vtloc", {"version": vtloc_version(),
                                     "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds")})
        if self.rig is not None:
            # JSON rather than YAML: the same typed config, and it parses 50x faster than PyYAML
            self._add_metadata("rig", {"name": self.rig.name,
                                       "config_json": json.dumps(typed_config.to_dict(self.rig), indent=1)})
            if codec.display_hints(self.rig):
                self._add_metadata("display", codec.display_hints(self.rig))
        for name, entries in user.items():
            if not isinstance(entries, dict):
                raise LogError(f"metadata {name!r}: expected a dict of values, got {type(entries).__name__}")
            self._add_metadata(str(name), entries)

    def _write_static(self, stamp_ns: int) -> None:
        self._static_written = True
        if self.rig is None:
            return
        for camera in self.rig.cameras:
            self._write_encoded(codec.encode_calibration(camera, stamp_ns), stamp_ns)
        self._write_encoded(codec.encode_gel_calibration(self.rig, stamp_ns), stamp_ns)
        self._write_encoded(codec.encode_static_transforms(self.rig, stamp_ns), stamp_ns)

    # ------------------------------------------------------------ low level

    def _channel(self, topic: str, schema: SchemaDef) -> int:
        known = self._channel_ids.get(topic)
        if known is not None:
            if known[1].name != schema.name:
                raise LogError(f"topic {topic} carries {known[1].name}; cannot also write {schema.name}")
            return known[0]
        schema_id = self._schema_ids.get(schema)
        if schema_id is None:
            schema_id = self._mcap.register_schema(schema.name, schema.encoding, schema.data) if schema.name else 0
            self._schema_ids[schema] = schema_id
        channel_id = self._mcap.register_channel(topic, schema.message_encoding, schema_id)
        self._channel_ids[topic] = (channel_id, schema)
        return channel_id

    def _write_encoded(self, enc: Encoded, log_time: int, publish_time: int | None = None, sequence: int = 0):
        channel_id = self._channel(enc.topic, enc.schema)
        self._mcap.add_message(channel_id, int(log_time), enc.data,
                               int(log_time if publish_time is None else publish_time), sequence)
        self.messages_written += 1
        self._bytes_since_flush += len(enc.data)

    def _maybe_flush_locked(self) -> None:
        """Close the chunk when it is full, or on the record count or time interval. Call between records."""
        if (self._bytes_since_flush >= self.chunk_size or self._since_flush >= self.flush_every_records
                or time.monotonic() - self._last_flush >= self.flush_interval_s):
            self._flush_locked()

    def _write_all(self, encoded: list[Encoded], stamp_ns: int) -> None:
        with self._lock:
            if not self._finalizer.alive:
                raise LogError(f"{self.path}: the log is closed")
            if not self._static_written:
                self._write_static(stamp_ns)
            for enc in encoded:
                self._write_encoded(enc, stamp_ns)
            self._since_flush += 1
            self._maybe_flush_locked()

    def _flush_if_due(self) -> None:
        with self._lock:
            if (self._finalizer.alive and self._since_flush
                    and time.monotonic() - self._last_flush >= self.flush_interval_s):
                self._flush_locked()

    def _flush_locked(self) -> None:
        self._mcap.flush()      # finishes the open chunk and flushes the file
        self._since_flush = 0
        self._bytes_since_flush = 0
        self._last_flush = time.monotonic()

    # ------------------------------------------------------------ public

    def _check_size(self, record) -> None:
        """Images must match the rig written to the log: readers take intrinsics from it."""
        if self.rig is None:
            return
        if isinstance(record, CameraFrame):
            names = [c.name for c in self.rig.cameras]
            if record.camera_id not in names:
                raise LogError(f"camera {record.camera_id!r} is not in rig {self.rig.name!r} (has {names})")
            cam = self.rig.camera(record.camera_id)
            want, got = (cam.height, cam.width), record.rgb.shape[:2]
        elif isinstance(record, GelSightFrame) and record.sensor_id == topics.DEFAULT_GELSIGHT_ID:
            want, got = (self.rig.gelsight.height, self.rig.gelsight.width), record.image.shape[:2]
        else:
            return
        if want != got:
            raise LogError(f"{type(record).__name__} at {record.stamp_ns} is {got[1]}x{got[0]}, but rig "
                           f"{self.rig.name!r} says {want[1]}x{want[0]}")

    def write(self, record) -> None:
        """Log one record (CameraFrame, GelSightFrame, RobotState, GroundTruth or GelSightTruth).

        With a rig, camera and GelSight images must have the rig's sizes (``LogError`` otherwise).
        """
        self._check_size(record)
        encoded = codec.encode_record(record, self.color_encoding, self.jpeg_quality)
        self._write_all(encoded, record.stamp_ns)

    def write_estimate(self, stamp_ns: int, world_T_obj, cov6x6, diagnostics: dict | None = None) -> None:
        """The object pose estimate (PoseInFrame) plus its exact pose, covariance and diagnostics (JSON)."""
        self._write_all(estimates.encode_estimate(stamp_ns, world_T_obj, cov6x6, diagnostics), stamp_ns)

    def write_poe(self, stamp_ns: int, camera_id: str, poe_px, goal_px=None) -> None:
        """A POE overlay (and the goal's image, when given) on ``camera_id``'s color image."""
        self._write_all([estimates.encode_poe(stamp_ns, camera_id, poe_px, goal_px)], stamp_ns)

    def write_mesh(self, stamp_ns: int, mesh_vertices, faces, world_T_obj) -> None:
        """The object mesh at the estimated pose, for Foxglove's 3D panel."""
        self._write_all([estimates.encode_mesh(stamp_ns, mesh_vertices, faces, world_T_obj)], stamp_ns)

    def copy_from(self, reader, skip_prefixes: tuple[str, ...] = (topics.ESTIMATE_PREFIX,)) -> int:
        """Copy another log's messages unchanged (in log-time order), except topics under
        ``skip_prefixes``, and its metadata entries this log does not have. Returns the messages copied.

        Calibration and static transforms are not copied when this writer writes its own from a rig.
        """
        copy = self.copier(reader, skip_prefixes)
        for raw in reader.raw_messages(copy.topics):
            copy(raw)
        return copy.copied

    def copier(self, reader, skip_prefixes: tuple[str, ...] = (topics.ESTIMATE_PREFIX,)) -> _Copier:
        """What ``copy_from`` does, one message at a time: copies ``reader``'s metadata now and returns a
        callable that copies each raw message it is given (others' topics are ignored), e.g. as the
        ``tee`` of ``reader.records``, so that a replay reads its input once."""
        skip = set()
        if self.rig is not None:
            skip = {t for t in reader.topics()
                    if (topics.parse(t) or ("",))[0] in ("camera_calibration", "gelsight_calibration", "tf_static")}
        keep = {t for t in reader.topics() if t not in skip and not t.startswith(tuple(skip_prefixes))}
        with self._lock:
            for name, entries in reader.metadata.items():
                if name not in self._metadata_names:
                    self._add_metadata(name, entries)
        return _Copier(self, keep)

    def _copy_message(self, raw, state: _Copier) -> None:
        with self._lock:
            if not self._finalizer.alive:
                raise LogError(f"{self.path}: the log is closed")
            if not self._static_written:
                self._write_static(raw.log_time)
            if raw.log_time != state.last_time:      # a record's messages share one log time
                self._maybe_flush_locked()
                self._since_flush += 1
                state.last_time = raw.log_time
            schema, data = legacy.upgrade(raw.schema, raw.data)      # older logs' JSON in today's form
            self._write_encoded(Encoded(raw.topic, schema, data), raw.log_time, raw.publish_time, raw.sequence)

    def flush(self) -> None:
        with self._lock:
            if self._finalizer.alive:
                self._flush_locked()

    def close(self) -> None:
        """Finish the file (chunk, index, footer) and close it. Safe to call more than once."""
        self._stop.set()
        with self._lock:
            if not self._finalizer.detach():
                return
            try:
                self._mcap.finish()
            except (OSError, ValueError) as exc:
                raise LogError(f"{self.path}: could not finish the log: {exc}") from exc
            finally:
                self._stream.close()

    @property
    def closed(self) -> bool:
        return not self._finalizer.alive

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _Copier:
    """Copies raw messages of the chosen topics into a ``LogWriter`` (see ``LogWriter.copier``); counts
    them, and the seconds spent."""

    def __init__(self, writer: LogWriter, keep_topics: set[str]):
        self.topics = keep_topics
        self.copied = 0
        self.seconds = 0.0
        self.last_time: int | None = None
        self._writer = writer

    def __call__(self, raw) -> None:
        if raw.topic not in self.topics:
            return
        t0 = time.perf_counter()
        self._writer._copy_message(raw, self)
        self.copied += 1
        self.seconds += time.perf_counter() - t0
