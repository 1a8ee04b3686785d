"""A ROS 2 bag read as a vtloc log: ``Ros2Bag(path, topic_map)``.

It reads rosbag2 directories (MCAP or sqlite3 storage) and bare ``.mcap`` / ``.db3`` files with
``rosbags``, without a ROS installation. On open it learns what the bag holds: its topics and types, which
of them feed which vtloc input (``inputs``), the static transforms, the cameras' intrinsics, whether the
hand pose can be had, and from these the rig (``rig``). It then offers what ``LogReader`` offers to a
replay and to ``vtloc inspect`` (``metadata``, ``rig``, ``topic_info()``, ``records(tee=...)``,
``skipped``, ``problems``), so that the pipeline cannot tell a bag from a log. ``records`` refuses a bag
without a required input with ``MissingTopicError``, which names what is missing and what the bag has.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import numpy as np

from vtloc.frontends.core import typed_config
from vtloc.frontends.core.errors import ConfigError, LogError, MissingTopicError
from vtloc.frontends.core.rig import RigConfig
from vtloc.fusion.log import topics as vtloc_topics
from vtloc.fusion.log.codec import BadMessageError
from vtloc.fusion.log.inputs import Input
from vtloc.fusion.log.reader import TopicInfo
from vtloc.fusion.log.ros2 import messages
from vtloc.fusion.log.ros2.copy import copy_messages
from vtloc.fusion.log.ros2.inputs import BagTopic, refusal, resolve_inputs
from vtloc.fusion.log.ros2.kinematics import BASE_LINK_T_BASE, URKinematics, load_kinematics
from vtloc.fusion.log.ros2.rig import bag_rig, rig_source
from vtloc.fusion.log.ros2.stream import Counters, Handlers, StampOrder
from vtloc.fusion.log.ros2.tf_tree import Lookup, TfTree
from vtloc.fusion.log.ros2.topic_map import TopicMap, load_topic_map
from vtloc.fusion.log.ros2.typestore import bag_types

log = logging.getLogger(__name__)

_PRESCAN_S = 2.0                 # static transforms, intrinsics and the first hand poses: the bag's start
_PRESCAN_MAX_S = 30.0            # ... unless the hand pose or a camera_info comes later, up to this
_UR_BASE = "base"                # the controller's base frame, where the driver's tool0_controller lives


def _open(path: Path):
    from rosbags.rosbag2 import Reader

    try:
        return Reader(path)
    except FileNotFoundError as exc:
        raise LogError(f"{path}: no such bag") from exc
    except Exception as exc:  # rosbags raises its own errors for a bag it cannot parse
        raise LogError(f"{path}: not a readable ROS 2 bag: {exc}") from exc


def _sqlite_distro(path: Path) -> str | None:
    """The distribution a sqlite3 bag's storage names (its ``schema`` table), for bags whose metadata.yaml
    predates the ``ros_distro`` key (Humble's)."""
    import sqlite3
    from contextlib import closing

    dbs = sorted(path.glob("*.db3")) if path.is_dir() else [path] if path.suffix == ".db3" else []
    if not dbs:
        return None
    try:
        with closing(sqlite3.connect(f"file:{dbs[0]}?mode=ro", uri=True)) as con:
            row = con.execute("SELECT ros_distro FROM schema").fetchone()
    except sqlite3.Error:
        return None
    return str(row[0]) if row else None


class Ros2Bag:
    def __init__(self, path: str | Path, topic_map: str | Path | TopicMap | None = None):
        self.path = Path(path)
        self.topic_map = load_topic_map(topic_map)
        self.problems: list[str] = []
        self.notes: list[str] = []
        self.skipped: dict[str, int] = {}
        self.complete = True
        self.counters = Counters()
        self._static = TfTree()
        m = self.topic_map
        self.hand_frame = "tool0_controller" if m.kinematics.source == "tool0_controller" else m.hand_frame
        try:
            with _open(self.path) as bag:
                self._learn(bag)
        except (LogError, ConfigError):
            raise
        except Exception as exc:  # a damaged bag fails inside rosbags in many ways: one clear line
            raise LogError(f"{self.path}: cannot read the bag: {type(exc).__name__}: {exc}") from exc

    # ------------------------------------------------------------ what the bag holds

    def _learn(self, bag) -> None:
        m = self.topic_map
        files = [p.suffix for p in self.path.iterdir()] if self.path.is_dir() else [self.path.suffix]
        self.storage = "mcap" if ".mcap" in files else "sqlite3" if ".db3" in files else "unknown"
        self.bag_distro = bag.ros_distro or _sqlite_distro(self.path)
        self._connections = list(bag.connections)
        self._topics: dict[str, BagTopic] = {}
        for c in self._connections:
            t = self._topics.setdefault(c.topic, BagTopic((), 0))
            t.msgtypes = (*t.msgtypes, c.msgtype) if c.msgtype not in t.msgtypes else t.msgtypes
            t.messages += c.msgcount
        self.types = bag_types(self._connections, m.distro, self.bag_distro)
        self.problems += self.types.problems
        self._span = (bag.start_time, bag.end_time) if bag.message_count else None
        rig_path, rig_data = rig_source(m.rig)
        names = [c.get("name") for c in rig_data.get("cameras", [])]
        self.inputs: list[Input] = resolve_inputs(m, names, self._topics, self.types.known)
        infos = self._prescan(bag)
        self.kinematics: URKinematics | None = None
        self._check_kinematics()
        cameras = {}
        for name, binding in m.cameras.items():
            if not self._input("color", name).ok:
                continue
            lookup = self._static.lookup(m.hand_frame, binding.frame) if binding.frame else None
            cameras[name] = {"intrinsics": infos.get(name), "hand_T_cam": None if lookup is None else lookup.a_T_b,
                             "prefer_tf": binding.extrinsics == "tf_static",
                             "has_depth": self._input("depth", name) is not None and self._input("depth", name).ok}
        self.rig: RigConfig = bag_rig(rig_path, rig_data, cameras, self.notes)
        for note in self.notes:
            log.info("%s: %s", self.path, note)

    def _input(self, role: str, sensor: str | None = None) -> Input | None:
        return next((i for i in self.inputs if i.role == role and i.sensor == sensor), None)

    def _deserialize(self, connection, raw: bytes):
        return self.types.typestore.deserialize_cdr(raw, connection.msgtype)

    def _prescan(self, bag) -> dict[str, dict]:
        """Static transforms, the first camera_info of each camera and the first hand poses."""
        wanted = {i.topic: i for i in self.inputs if i.ok and i.role in ("tf_static", "camera_info", "kinematics")}
        conns = [c for c in self._connections if c.topic in wanted and c.msgtype == wanted[c.topic].msgtype]
        infos: dict[str, dict] = {}
        self._first_hand: str | None = None
        seen_hand = 0
        start = None if self._span is None else self._span[0]
        end = None if start is None else start + round(_PRESCAN_S * 1e9)
        cap = None if start is None else start + round(_PRESCAN_MAX_S * 1e9)
        for connection, log_time, raw in bag.messages(conns) if conns else ():
            item = wanted[connection.topic]
            try:
                msg = self._deserialize(connection, raw)
                if item.role == "tf_static" or (item.role == "kinematics" and item.msgtype.startswith("tf2_msgs")):
                    for tr in msg.transforms:
                        T = messages.matrix_from_transform(tr.transform.translation, tr.transform.rotation)
                        self._static.set(tr.header.frame_id, tr.child_frame_id, T, messages.stamp_ns(tr.header),
                                         static=item.role == "tf_static")
                    if item.role == "kinematics":
                        seen_hand += 1
                elif item.role == "camera_info" and item.sensor not in infos:
                    infos[item.sensor] = messages.intrinsics(msg, connection.topic)
                elif item.role == "kinematics":
                    seen_hand += 1
                    self._first_hand = self._first_hand or ",".join(msg.name)
            except BadMessageError as exc:
                self.problems.append(str(exc))
            except Exception as exc:  # an undecodable message in the prescan is reported, not fatal
                self.problems.append(f"{connection.topic}: undecodable {connection.msgtype}: {exc}")
            cams_done = all(i.sensor in infos for i in self.inputs if i.role == "camera_info" and i.ok)
            if end is not None and ((log_time > end and cams_done and seen_hand) or log_time > cap):
                break
        for item in self.inputs:
            if item.role == "camera_info" and item.ok and item.sensor not in infos:
                item.status, item.detail = "unusable", "no calibration in its messages; the rig's intrinsics are used"
        return infos

    def _check_kinematics(self) -> None:
        """Whether the hand pose can be had, and the fixed transforms around the kinematic chain."""
        m, item = self.topic_map, self._input("kinematics")
        self.world_T_base = np.eye(4)
        self.tool_T_hand = np.eye(4)
        if m.kinematics.source == "tool0_controller" and self._static.lookup("base_link", _UR_BASE) is None:
            self._static.set("base_link", _UR_BASE, BASE_LINK_T_BASE, 0, static=True)   # the UR's fixed turn
        if not item.ok:
            return
        if m.kinematics.source == "joint_states":
            self.kinematics = load_kinematics(m.kinematics.model)
            for frame, attr, a, b in (("world", "world_T_base", m.world_frame, "base_link"),
                                      ("hand", "tool_T_hand", "tool0", m.hand_frame)):
                found = self._static.lookup(a, b)
                if found is None:
                    item.status = "unusable"
                    item.detail = f"no /tf_static transform {a} -> {b} for the {frame} frame"
                    return
                setattr(self, attr, found.a_T_b)
            if self._first_hand is not None and not all(n in self._first_hand.split(",")
                                                        for n in m.kinematics.joint_names):
                item.status = "unusable"
                item.detail = f"its joints are {self._first_hand}; the map wants {', '.join(m.kinematics.joint_names)}"
            return
        if m.kinematics.source == "tool0_controller" and m.hand_frame != "tool0":
            found = self._static.lookup("tool0", m.hand_frame)
            if found is None:
                item.status, item.detail = "unusable", f"no /tf_static transform tool0 -> {m.hand_frame}"
                return
            self.tool_T_hand = found.a_T_b
        if self.hand_lookup(self._static) is None:
            item.status = "unusable"
            item.detail = (f"no transform {m.world_frame} -> {self.hand_frame} near its start "
                           f"(transforms: {', '.join(self._static.edges()) or 'none'})")

    def hand_lookup(self, tree: TfTree) -> Lookup | None:
        return tree.lookup(self.topic_map.world_frame, self.hand_frame)

    def static_tree(self) -> TfTree:
        """A tree with the bag's static transforms only, to start a record pass from."""
        tree = TfTree()
        tree.links = {k: v for k, v in self._static.links.items() if v.static}
        return tree

    # ------------------------------------------------------------ LogReader's view

    @property
    def metadata(self) -> dict[str, dict[str, str]]:
        return {"ros2_bag": {"path": str(self.path), "storage": self.storage, "ros_distro": str(self.bag_distro),
                             "typestore": self.types.distro, "topic_map": self.topic_map.name,
                             "topic_map_json": json.dumps(typed_config.to_dict(self.topic_map))}}

    def topics(self) -> list[str]:
        """The vtloc topics the records travel on when a replay copies them into its output."""
        out = [vtloc_topics.ROBOT_STATE, vtloc_topics.ROBOT_POSE, vtloc_topics.TF]
        for item in self.inputs:
            if item.ok and item.role == "color":
                out.append(vtloc_topics.camera_color(item.sensor))
            elif item.ok and item.role == "depth":
                out.append(vtloc_topics.camera_depth(item.sensor))
            elif item.ok and item.role == "gelsight":
                out.append(vtloc_topics.gelsight_image())
        return out

    def topic_info(self) -> dict[str, TopicInfo]:
        return {t: TopicInfo(t, ", ".join(info.msgtypes), "cdr", info.messages)
                for t, info in sorted(self._topics.items())}

    @property
    def message_count(self) -> int:
        return sum(t.messages for t in self._topics.values())

    @property
    def time_range_ns(self) -> tuple[int, int] | None:
        return self._span

    @property
    def truncated(self) -> bool:
        return False

    def expected_topics(self) -> list[str]:
        """None: what a bag lacks is said by its ``inputs``, against the topic map."""
        return []

    def refusal(self) -> list[str]:
        return refusal(self.inputs)

    def require(self, required: Iterable[str] = ()) -> None:
        lines = self.refusal()
        if lines:
            raise MissingTopicError(
                f"{self.path}: cannot replay this bag with the topic map {self.topic_map.name!r}: "
                + "; ".join(lines) + f". The bag has: {', '.join(self._topics) or 'no topics'}")

    # ------------------------------------------------------------ streaming

    def records(self, require: Iterable[str] = (), estimates: bool = False,
                tee: Callable | None = None) -> Iterator:
        """The bag's records in stamp order (see ``stream``); ``tee`` gets each record's vtloc messages
        before the record is yielded, as a replay copies its inputs. Refuses an unusable bag here."""
        self.require(require)
        return self._records(tee)

    def _records(self, tee) -> Iterator:
        self.counters = Counters()
        order = StampOrder(round(self.topic_map.reorder_window_s * 1e9))
        handlers = Handlers(self, order, self.counters)
        start, stop = self._time_range()
        with _open(self.path) as bag:
            conns = [c for c in bag.connections if c.topic in handlers.table]
            for connection, log_time, raw in bag.messages(conns, start, stop) if conns else ():
                try:
                    handlers.table[connection.topic](self._deserialize(connection, raw), log_time, connection.topic)
                except BadMessageError as exc:
                    self.counters.skip(self.path, connection.topic, str(exc))
                except Exception as exc:  # a message rosbags cannot deserialize must not stop the stream
                    self.counters.skip(self.path, connection.topic, f"{type(exc).__name__}: {exc}")
                handlers.expire()
                yield from copy_messages(order.release(handlers.margin_ns), tee)
        order.frontier = 1 << 62
        handlers.expire()
        yield from copy_messages(order.flush(), tee)
        self._report_pass()

    def _time_range(self) -> tuple[int | None, int | None]:
        tr = self.topic_map.time_range
        if self._span is None:
            return None, None
        t0 = self._span[0]
        return (None if tr.start_s is None else t0 + round(tr.start_s * 1e9),
                None if tr.end_s is None else t0 + round(tr.end_s * 1e9))

    def _report_pass(self) -> None:
        c = self.counters
        self.skipped = dict(c.skipped)
        for topic, n in c.log_time_stamps.items():
            line = f"{topic}: {n} message(s) with a zero header stamp; their log time was used"
            if line not in self.notes:
                self.notes.append(line)
                log.warning("%s: %s", self.path, line)
        for topic, n in c.unpaired_color.items():
            line = f"{topic}: {n} colour frame(s) had no depth image within the pairing tolerance"
            if line not in self.notes:
                self.notes.append(line)
        if self.skipped:
            log.warning("%s: skipped %d bad message(s): %s", self.path, sum(self.skipped.values()), self.skipped)

    def __enter__(self) -> Ros2Bag:
        return self

    def __exit__(self, *exc) -> None:
        return None
