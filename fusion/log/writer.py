"""The MCAP recorder: records and estimates → a chunked, zstd-compressed log that Foxglove opens as is.

``LogWriter`` writes metadata (vtloc version, rig config, object reference) on open, the rig's camera
calibrations and static transforms with the first record, and then one or more messages per record
(``codec``). It flushes the open chunk to disk every ``flush_interval_s`` seconds or
``flush_every_records`` records, from a background thread too when no records come, so a crash loses at
most that much; and it finishes the file (index and footer) on every way out: ``close()``, the context
manager, garbage collection and interpreter exit.

The file is written beside its target (``frontends.core.outputs.AtomicFile``: ``writing_path``) and renamed
into place when it is finished, so the target never holds half a log; the writer refuses a target that is
one of its ``inputs``. A log finished on a way out that is not ``close()`` (an exception, a signal, the
finalizer) carries a ``vtloc_partial`` metadata entry saying why; ``close(partial=...)`` writes one on
purpose. A write that fails (a full disk) removes the unfinished file and raises ``LogError`` naming the
target; a process killed outright keeps what was flushed in the file at ``writing_path``.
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

from vtloc.frontends.core import interrupts, typed_config
from vtloc.frontends.core.errors import Interrupted, LogError, OutputError
from vtloc.frontends.core.outputs import AtomicFile, os_error_text
from vtloc.frontends.core.records import CameraFrame, GelSightFrame
from vtloc.frontends.core.rig import RigConfig
from vtloc.fusion.log import codec, estimates, legacy, topics
from vtloc.fusion.log.codec import Encoded, SchemaDef
from vtloc.fusion.log.reader import PARTIAL_METADATA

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


def _finish_quietly(mcap: Writer, out: AtomicFile, path: Path, stop: threading.Event) -> None:
    """Last-resort close from the finalizer: finish the file, marked partial, so it has an index; never
    raise at exit. When even that fails, the unfinished file stays at its temporary path."""
    stop.set()
    try:
        mcap.add_metadata(PARTIAL_METADATA, {"reason": "the writer was never closed (finished at exit)"})
        mcap.finish()
        out.commit()
    except Exception as exc:  # at interpreter exit a failure can only be logged
        log.error("%s: could not finish the log (what was flushed is in %s): %s", path, out.tmp or path, exc)


class LogWriter:
    """Write a vtloc log. Use as a context manager, or call ``close()``.

    ``metadata`` maps metadata names to dicts (values that are not strings are stored as JSON), for
    example ``{"object": object_metadata("bolt", mesh_path), "scenario": {...}}``. ``inputs`` are files the
    log must never replace (a replay's input log); ``overwrite=False`` refuses an existing target.
    """

    def __init__(self, path: str | Path, rig: RigConfig | None = None, metadata: dict | None = None,
                 color_encoding: str = "jpeg", *, jpeg_quality: int = 95, compression: str = "zstd",
                 chunk_size: int = 1 << 20, flush_interval_s: float = 1.0, flush_every_records: int = 1000,
                 background_flush: bool = True, inputs: tuple = (), overwrite: bool = True):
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
        self._out = AtomicFile(self.path, inputs=inputs, overwrite=overwrite)   # committed by close()
        self._stream = self._out.stream
        # The writer never closes a chunk by itself (chunk_size is effectively infinite): LogWriter closes
        # chunks between records, so a truncated file never holds half a record (color without its depth).
        self._mcap = Writer(self._stream, chunk_size=1 << 62, compression=_COMPRESSION[compression])
        self.chunk_size = int(chunk_size)
        self._stop = threading.Event()
        self._finalizer = weakref.finalize(self, _finish_quietly, self._mcap, self._out, self.path, self._stop)
        self._lock = threading.Lock()
        self._schema_ids: dict[SchemaDef, int] = {}
        self._channel_ids: dict[str, tuple[int, SchemaDef]] = {}
        self._metadata_names: set[str] = set()
        self._static_written = False
        self._since_flush = 0
        self._bytes_since_flush = 0
        self._last_flush = time.monotonic()
        self._flush_error: OSError | None = None
        self.messages_written = 0
        try:
            self._mcap.start(profile="", library=f"vtloc/{vtloc_version()}")
            self._write_metadata(metadata or {})
            self._stream.flush()        # a session that dies at once still leaves a readable, empty log
        except OSError as exc:
            self._fail(exc)
        except BaseException:
            self.abort()
            raise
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
        with interrupts.deferred(), self._lock:      # a signal never cuts a record in half
            if not self._finalizer.alive:
                raise LogError(f"{self.path}: the log is closed")
            try:
                if self._flush_error is not None:
                    raise self._flush_error
                if not self._static_written:
                    self._write_static(stamp_ns)
                for enc in encoded:
                    self._write_encoded(enc, stamp_ns)
                self._since_flush += 1
                self._maybe_flush_locked()
            except OSError as exc:
                self._fail_locked(exc)

    def _fail_locked(self, exc: OSError) -> None:
        """A write failed (a full disk, a lost device): drop the unfinished file and raise ``LogError``."""
        self._stop.set()
        if self._finalizer.detach():
            self._out.abort()
        raise LogError(f"{self.path}: could not write the log: {os_error_text(exc)}") from exc

    def _fail(self, exc: OSError) -> None:
        with self._lock:
            self._fail_locked(exc)

    def _flush_if_due(self) -> None:
        with self._lock:
            if (self._finalizer.alive and self._since_flush
                    and time.monotonic() - self._last_flush >= self.flush_interval_s):
                try:
                    self._flush_locked()
                except OSError as exc:  # the flusher thread cannot raise to anyone: the next write reports it
                    self._flush_error = exc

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
        with interrupts.deferred(), self._lock:
            if not self._finalizer.alive:
                raise LogError(f"{self.path}: the log is closed")
            try:
                if not self._static_written:
                    self._write_static(raw.log_time)
                if raw.log_time != state.last_time:      # a record's messages share one log time
                    self._maybe_flush_locked()
                    self._since_flush += 1
                    state.last_time = raw.log_time
                schema, data = legacy.upgrade(raw.schema, raw.data)      # older logs' JSON in today's form
                self._write_encoded(Encoded(raw.topic, schema, data), raw.log_time, raw.publish_time, raw.sequence)
            except OSError as exc:
                self._fail_locked(exc)

    def flush(self) -> None:
        with interrupts.deferred(), self._lock:
            if self._finalizer.alive:
                try:
                    self._flush_locked()
                except OSError as exc:
                    self._fail_locked(exc)

    @property
    def writing_path(self) -> Path:
        """Where the log is being written until ``close()`` renames it onto ``path``."""
        return self._out.tmp or self.path

    def close(self, partial: str | dict | None = None) -> None:
        """Finish the file (chunk, index, footer) and rename it onto the target. Safe to call more than once.

        ``partial`` (a reason, or a dict of strings with a ``reason``) marks the log as partial: it holds
        less than its input or session had. Raises ``LogError`` when the disk refuses the data; the unfinished
        file is then removed and the target left as it was.
        """
        self._stop.set()
        with interrupts.deferred(), self._lock:
            if not self._finalizer.detach():
                return
            try:
                if partial is not None:
                    entry = {"reason": partial} if isinstance(partial, str) else dict(partial)
                    self._mcap.add_metadata(PARTIAL_METADATA, {str(k): str(v) for k, v in entry.items()})
                self._mcap.finish()
            except (OSError, ValueError) as exc:
                self._out.abort()
                text = os_error_text(exc) if isinstance(exc, OSError) else str(exc)
                raise LogError(f"{self.path}: could not finish the log: {text}") from exc
            except BaseException:
                self._out.abort()
                raise
            try:
                self._out.commit()
            except OutputError as exc:
                raise LogError(str(exc)) from exc.__cause__

    def abort(self) -> None:
        """Give up the log: the unfinished file is removed, the target left as it was. Never raises."""
        self._stop.set()
        with self._lock:
            if self._finalizer.detach():
                self._out.abort()

    @property
    def closed(self) -> bool:
        return not self._finalizer.alive

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
            return
        # Leaving on an error: keep what was written, marked partial, unless the error is the disk's (then
        # nothing more can be written); never let a second failure hide the first.
        if isinstance(exc, (OSError, LogError)) and not isinstance(exc, Interrupted):
            self.abort()
            return
        try:
            self.close(partial=f"ended early: {exc or exc_type.__name__}")
        except LogError as second:
            log.debug("%s: %s", self.path, second)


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
