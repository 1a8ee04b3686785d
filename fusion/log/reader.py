"""Streaming reader of vtloc MCAP logs, and of logs from other recorders with the same content.

``LogReader(path)`` learns on open what the log holds: from the summary section of a complete, indexed
file (``summary``, nothing decompressed), or else by scanning it once without decoding messages: schemas,
channels, metadata, message counts and the problems found (truncation, skipped chunks). ``records()`` then
streams the file again and yields ``frontends.records`` objects in log-time order with bounded memory:

- the scan knows every chunk's start time, so a message is released as soon as no later chunk can hold
  an earlier one; a reorder buffer cap (``max_reorder_bytes``) bounds memory on badly ordered files;
- a truncated or damaged file is read up to its last intact chunk, with a warning;
- bad frames (a size that does not fit the data or differs from the log's rig, undecodable JPEG, bad
  JSON) are skipped with a warning and counted in ``reader.skipped``; unknown topics are ignored;
- a missing required topic raises ``MissingTopicError`` naming the topics the file has;
- a log that a writer finished early (an interrupted replay, a failed session) says so: ``partial``.

Everything in the file is untrusted: metadata is parsed defensively (``rig`` is None, with a problem, when
it is damaged), and messages whose log times lie outside the plausible range are counted as a problem.
"""

from __future__ import annotations

import heapq
import itertools
import json
import logging
from array import array
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from vtloc.frontends.core import typed_config
from vtloc.frontends.core.errors import MissingTopicError
from vtloc.frontends.core.rig import RigConfig
from vtloc.fusion.log import decode, topics
from vtloc.fusion.log.codec import BadMessageError, SchemaDef
from vtloc.fusion.log.decode import MAX_PLAUSIBLE_STAMP_NS, ImagePart
from vtloc.fusion.log.estimates import decode_estimate
from vtloc.fusion.log.inputs import Input, log_inputs
from vtloc.fusion.log.stream import EventKind, iter_events
from vtloc.fusion.log.summary import read_summary

log = logging.getLogger(__name__)

_JSON_ROLES = {"robot_state", "truth_state", "estimate_diagnostics"}
_RECORD_ROLES = {"camera_color", "camera_depth", "gelsight_image", "robot_state", "truth_state",
                 "truth_gelsight_depth", "truth_gelsight_normals", "truth_gelsight_mask"}
_WARN_PER_TOPIC = 3          # individual warnings per topic before they go to debug level
PARTIAL_METADATA = "vtloc_partial"   # the metadata entry of a log finished before its input or session ended


def _implausible(count: int | None, topics_: list[str] = ()) -> str:
    where = f" on {', '.join(sorted(topics_))}" if topics_ else ""
    what = f"{count} messages have" if count is not None else "messages have"
    return f"{what} implausible log times{where} (past 2^62 ns, the year 2116)"


@dataclass
class TopicInfo:
    topic: str
    schema_name: str
    message_encoding: str
    messages: int = 0
    first_ns: int | None = None
    last_ns: int | None = None


@dataclass
class RawMessage:
    topic: str
    schema: SchemaDef
    log_time: int
    publish_time: int
    sequence: int
    data: bytes


class LogReader:
    """Read a vtloc log (or a compatible one). ``records()`` streams it.

    ``use_summary=False`` scans the whole file on open even when it has a summary, so that damage inside
    chunks is reported before any record is read. ``warn=False`` logs the problems at debug level only, for
    a caller that reports ``problems`` and ``skipped`` itself (``vtloc inspect``), so nothing is said twice.
    """

    def __init__(self, path: str | Path, *, max_reorder_bytes: int = 256 << 20, use_summary: bool = True,
                 warn: bool = True):
        self.path = Path(path)
        self._warning = logging.WARNING if warn else logging.DEBUG
        self.max_reorder_bytes = int(max_reorder_bytes)
        self.metadata: dict[str, dict[str, str]] = {}
        self.problems: list[str] = []
        self.skipped: dict[str, int] = {}
        self.complete = False
        self._schemas: dict[int, object] = {}
        self._channels: dict[int, object] = {}
        self._unit_starts = array("q")
        self._info: dict[str, TopicInfo] = {}
        self._rig: RigConfig | None = None
        self._rig_parsed = False
        summary = read_summary(self.path) if use_summary else None
        self._scanned = summary is None
        if summary is None:
            self._scan()
        else:
            self._use_summary(summary)

    # ------------------------------------------------------------ scan

    def _scan(self) -> None:
        undeclared = implausible = 0
        for ev in iter_events(self.path):
            if ev.kind is EventKind.SCHEMA:
                self._schemas.setdefault(ev.record.id, ev.record)
            elif ev.kind is EventKind.CHANNEL:
                self._channels.setdefault(ev.record.id, ev.record)
            elif ev.kind is EventKind.METADATA:
                self.metadata[ev.record.name] = dict(ev.record.metadata)
            elif ev.kind is EventKind.UNIT:
                if ev.unit == len(self._unit_starts):
                    self._unit_starts.append(min(ev.start_ns, (1 << 63) - 1))
            elif ev.kind is EventKind.MESSAGE:
                msg = ev.record
                info = self._topic_info_for(msg.channel_id)
                if info is None:
                    undeclared += 1
                    continue
                if msg.log_time >= MAX_PLAUSIBLE_STAMP_NS:
                    implausible += 1
                info.messages += 1
                info.first_ns = msg.log_time if info.first_ns is None else min(info.first_ns, msg.log_time)
                info.last_ns = msg.log_time if info.last_ns is None else max(info.last_ns, msg.log_time)
            elif ev.kind is EventKind.PROBLEM:
                self.problems.append(ev.text)
            elif ev.kind is EventKind.END:
                self.complete = ev.complete
                if not ev.complete:
                    self.problems.append(f"incomplete: {ev.text}")
        if undeclared:
            self.problems.append(f"{undeclared} messages on channels that are never declared were skipped")
        if implausible:
            self.problems.append(_implausible(implausible))
        for channel in self._channels.values():   # declared channels without messages still count as present
            self._topic_info_for(channel.id)
        if self.problems:
            what = "truncated or damaged" if not self.complete else "damaged"
            log.log(self._warning, "%s: log is %s; reading what is intact (%d problem%s): %s", self.path, what,
                        len(self.problems), "" if len(self.problems) == 1 else "s", "; ".join(self.problems[:5]))

    def _use_summary(self, summary) -> None:
        """Take what a scan would find from the summary section of a complete, indexed log."""
        self.complete = True
        self._schemas = dict(summary.schemas)
        self._channels = dict(summary.channels)
        self.metadata = dict(summary.metadata)
        self._unit_starts.extend(min(t, (1 << 63) - 1) for t in summary.chunk_starts)
        for channel in self._channels.values():
            info = self._topic_info_for(channel.id)
            info.messages += summary.counts.get(channel.id, 0)
            if channel.id in summary.first_last:
                lo, hi = summary.first_last[channel.id]
                info.first_ns = lo if info.first_ns is None else min(info.first_ns, lo)
                info.last_ns = hi if info.last_ns is None else max(info.last_ns, hi)
        late = [i for i in self._info.values() if i.last_ns is not None and i.last_ns >= MAX_PLAUSIBLE_STAMP_NS]
        if late:
            self.problems.append(_implausible(None, [i.topic for i in late]))

    def _topic_info_for(self, channel_id: int) -> TopicInfo | None:
        channel = self._channels.get(channel_id)
        if channel is None:
            return None
        info = self._info.get(channel.topic)
        if info is None:
            schema = self._schemas.get(channel.schema_id)
            info = TopicInfo(channel.topic, schema.name if schema else "", channel.message_encoding)
            self._info[channel.topic] = info
        return info

    # ------------------------------------------------------------ summary

    @property
    def partial(self) -> dict[str, str] | None:
        """The ``vtloc_partial`` entry (``reason`` and what was covered) of a log that its writer finished
        before the input or session ended, else None."""
        entry = self.metadata.get(PARTIAL_METADATA)
        if entry is None:
            return None
        return dict(entry) if isinstance(entry, dict) and entry else {"reason": "unknown"}

    @property
    def truncated(self) -> bool:
        """The file ends before its footer (a recorder that crashed, or a cut copy)."""
        return not self.complete

    def topics(self) -> list[str]:
        return sorted(self._info)

    def topic_info(self) -> dict[str, TopicInfo]:
        return dict(sorted(self._info.items()))

    @property
    def message_count(self) -> int:
        return sum(i.messages for i in self._info.values())

    @property
    def time_range_ns(self) -> tuple[int, int] | None:
        firsts = [i.first_ns for i in self._info.values() if i.first_ns is not None]
        lasts = [i.last_ns for i in self._info.values() if i.last_ns is not None]
        return (min(firsts), max(lasts)) if firsts else None

    @property
    def rig(self) -> RigConfig | None:
        """The rig recorded in the log's metadata (``rig.config_json``, or ``config_yaml`` from other tools),
        or None when there is none or it is invalid."""
        if not self._rig_parsed:
            self._rig_parsed = True
            entry = self.metadata.get("rig", {})
            text = entry.get("config_json", entry.get("config_yaml"))
            if text is not None:
                try:
                    data = json.loads(text) if "config_json" in entry else yaml.safe_load(text)
                    self._rig = typed_config.from_dict(RigConfig, data, source=f"{self.path} rig metadata")
                except Exception as exc:  # any damage to the text leaves the log usable without a rig
                    self.problems.append(f"rig metadata is invalid: {exc}")
                    log.log(self._warning, "%s: rig metadata is invalid, ignoring it: %s", self.path, exc)
        return self._rig

    @property
    def inputs(self) -> list[Input]:
        """Which topic feeds which input (a vtloc log's are its own topics; none is required)."""
        return log_inputs(self.rig, self._info)

    def expected_topics(self) -> list[str]:
        """The topics a vtloc log recorded with its rig should have (none without a rig)."""
        return [] if self.rig is None else topics.expected(self.rig)

    def refusal(self) -> list[str]:
        return []

    def require(self, required: Iterable[str]) -> None:
        """Raise ``MissingTopicError`` unless every required topic is in the log.

        ``/robot/state`` is also satisfied by ``/robot/world_T_hand``, which the reader falls back to.
        """
        have = set(self._info)
        missing = [t for t in required
                   if t not in have and not (t == topics.ROBOT_STATE and topics.ROBOT_POSE in have)]
        if missing:
            raise MissingTopicError(
                f"{self.path}: missing required topic{'s' if len(missing) > 1 else ''} {', '.join(missing)}; "
                f"the log has: {', '.join(self.topics()) or 'no topics'}")

    # ------------------------------------------------------------ streaming

    def raw_messages(self, topic_filter: Iterable[str] | None = None) -> Iterator[RawMessage]:
        """Undecoded messages in log-time order (for copying a log), optionally only the given topics."""
        wanted = None if topic_filter is None else set(topic_filter)
        starts = np.frombuffer(self._unit_starts, dtype=np.int64) if len(self._unit_starts) else np.zeros(0, np.int64)
        later_min = np.minimum.accumulate(starts[::-1])[::-1] if starts.size else starts
        heap: list = []
        order = itertools.count()
        buffered = 0
        warned_order = False
        for ev in iter_events(self.path):
            if ev.kind in (EventKind.PROBLEM, EventKind.END) and not self._scanned:
                # opened from the summary: damage inside the data shows up only now
                if ev.kind is EventKind.PROBLEM or not ev.complete:
                    text = ev.text if ev.kind is EventKind.PROBLEM else f"incomplete: {ev.text}"
                    if text not in self.problems:
                        self.problems.append(text)
                        log.log(self._warning, "%s: %s; reading what is intact", self.path, text)
            elif ev.kind is EventKind.UNIT:
                bound = int(later_min[ev.unit]) if ev.unit < later_min.size else ev.start_ns
                while heap and heap[0][0] < bound:
                    item = heapq.heappop(heap)
                    buffered -= len(item[2].data)
                    yield item[2]
            elif ev.kind is EventKind.MESSAGE:
                msg = ev.record
                channel = self._channels.get(msg.channel_id)
                if channel is None or (wanted is not None and channel.topic not in wanted):
                    continue
                schema = self._schemas.get(channel.schema_id)
                sdef = SchemaDef(schema.name, schema.encoding, schema.data, channel.message_encoding) if schema \
                    else SchemaDef("", "", b"", channel.message_encoding)
                raw = RawMessage(channel.topic, sdef, msg.log_time, msg.publish_time, msg.sequence, bytes(msg.data))
                heapq.heappush(heap, (msg.log_time, next(order), raw))
                buffered += len(msg.data)
                while buffered > self.max_reorder_bytes and len(heap) > 1:
                    if not warned_order:
                        warned_order = True
                        log.log(self._warning, "%s: messages are out of time order beyond the %d-byte reorder buffer; "
                                    "some are yielded out of order", self.path, self.max_reorder_bytes)
                    item = heapq.heappop(heap)
                    buffered -= len(item[2].data)
                    yield item[2]
        while heap:
            yield heapq.heappop(heap)[2]

    def _skip(self, topic: str, reason: str) -> None:
        n = self.skipped.get(topic, 0) + 1
        self.skipped[topic] = n
        level = self._warning if n <= _WARN_PER_TOPIC else logging.DEBUG
        log.log(level, "%s: skipped a bad message on %s: %s", self.path, topic, reason)

    def records(self, require: Iterable[str] = (), estimates: bool = False,
                tee: Callable[[RawMessage], None] | None = None) -> Iterator:
        """Records (``CameraFrame``, ``GelSightFrame``, ``RobotState``, ``GroundTruth``,
        ``GelSightTruth``; plus ``LoggedEstimate`` when ``estimates``) in log-time order.

        ``tee`` gets every message of the log undecoded, in the same pass and order, before its record is
        decoded (a replay copies its inputs this way, reading the file once).
        A missing required topic raises ``MissingTopicError`` here, before iteration starts.
        """
        self.require(require)
        return self._records(estimates, tee)

    def _records(self, estimates: bool, tee: Callable[[RawMessage], None] | None = None) -> Iterator:
        self.skipped = {}                # counts describe the latest pass
        roles = set(_RECORD_ROLES)
        if topics.ROBOT_STATE not in self._info:
            roles.add("robot_pose")      # a log from another recorder: take the pose from PoseInFrame
        if estimates:
            roles.add("estimate_diagnostics")
        routes = {}
        for topic in self._info:
            parsed = topics.parse(topic)
            if parsed and parsed[0] in roles:
                routes[topic] = parsed
        sizes = self._image_sizes()
        pending: dict[tuple, dict] = {}   # (group, sensor, stamp) -> {"log_time", "parts"}
        for raw in self.raw_messages(None if tee is not None else routes):
            if tee is not None:
                tee(raw)
                if raw.topic not in routes:
                    continue
            yield from self._finish_groups(pending, before_ns=raw.log_time)
            role, sensor = routes[raw.topic]
            expected = "json" if role in _JSON_ROLES else "protobuf"
            if raw.schema.message_encoding != expected:
                self._skip(raw.topic, f"message encoding {raw.schema.message_encoding!r}, expected {expected!r}")
                continue
            try:
                if role == "estimate_diagnostics":
                    out = decode_estimate(raw.data)
                else:
                    out = decode.decode(role, sensor, raw.schema.name, raw.data, raw.log_time)
            except BadMessageError as exc:
                self._skip(raw.topic, str(exc))
                continue
            except Exception as exc:  # a decoder library failing on garbage must not stop the stream
                self._skip(raw.topic, f"{type(exc).__name__}: {exc}")
                continue
            expected_size = sizes.get((role, sensor))
            image = out.array if isinstance(out, ImagePart) else getattr(out, "image", None)
            if expected_size is not None and image is not None and image.shape[:2] != expected_size:
                self._skip(raw.topic, f"image is {image.shape[1]}x{image.shape[0]}, the rig says "
                                      f"{expected_size[1]}x{expected_size[0]}")
                continue
            if isinstance(out, ImagePart):
                group = "camera" if role in ("camera_color", "camera_depth") else "gelsight_truth"
                entry = pending.setdefault((group, sensor, out.stamp_ns), {"log_time": raw.log_time, "parts": {}})
                if role in entry["parts"]:
                    self._skip(raw.topic, f"duplicate message at stamp {out.stamp_ns}")
                    continue
                entry["parts"][role] = (raw.topic, out)
            elif out is not None:
                yield out
        yield from self._finish_groups(pending, before_ns=None)
        if self.skipped:
            log.log(self._warning, "%s: skipped %d bad message(s): %s", self.path, sum(self.skipped.values()),
                    self.skipped)

    def _image_sizes(self) -> dict[tuple[str, str | None], tuple[int, int]]:
        """(role, sensor) -> (height, width) that the log's rig prescribes; empty without a rig."""
        rig = self.rig
        if rig is None:
            return {}
        sizes = {("gelsight_image", topics.DEFAULT_GELSIGHT_ID): (rig.gelsight.height, rig.gelsight.width)}
        for cam in rig.cameras:
            sizes[("camera_color", cam.name)] = sizes[("camera_depth", cam.name)] = (cam.height, cam.width)
        return sizes

    def _finish_groups(self, pending: dict, before_ns: int | None) -> Iterator:
        """Assemble the multi-topic records whose log time has passed (all of them when before_ns is None)."""
        if not pending:
            return
        done = [k for k, v in pending.items() if before_ns is None or v["log_time"] < before_ns]
        done.sort(key=lambda k: pending[k]["log_time"])
        for key in done:
            group, _sensor, stamp = key
            parts = pending.pop(key)["parts"]
            try:
                if group == "camera":
                    color = parts.get("camera_color", (None, None))[1]
                    depth = parts.get("camera_depth", (None, None))[1]
                    yield decode.assemble_camera(color, depth)
                else:
                    yield decode.assemble_gelsight_truth({r: p for r, (_t, p) in parts.items()}, stamp)
            except BadMessageError as exc:
                for topic, _part in parts.values():
                    self._skip(topic, str(exc))

    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, *exc) -> None:
        return None

