"""The record pass over a bag: ROS messages in, vtloc records out, in the order a vtloc log is read.

Each bound topic has a handler that turns its messages into records (``RobotState`` from /tf or from
/joint_states through forward kinematics, ``CameraFrame`` from a colour image joined with the depth
image of the nearest stamp, ``GelSightFrame``). A bag is ordered by receive time, vtloc by stamps: the
records wait in a window (``reorder_window_s``) and come out in stamp order, and at equal stamps robot
states, then the GelSight, then the cameras in rig order, as a vtloc log reads.
"""

from __future__ import annotations

import heapq
import itertools
import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.core.records import CameraFrame, EncodedRGB, GelSightFrame, RobotState
from vtloc.fusion.log.codec import BadMessageError
from vtloc.fusion.log.ros2 import messages
from vtloc.fusion.log.ros2.kinematics import joints_by_name
from vtloc.fusion.log.ros2.tf_tree import TfTree
from vtloc.fusion.log.ros2.topic_map import StampConfig

log = logging.getLogger(__name__)

RANK_ROBOT, RANK_GELSIGHT, RANK_CAMERA = 0, 1, 2


@dataclass
class Counters:
    """What the pass skipped or fell back on, per topic."""

    skipped: dict[str, int] = field(default_factory=dict)
    log_time_stamps: dict[str, int] = field(default_factory=dict)    # header stamp zero: log time used
    unpaired_color: dict[str, int] = field(default_factory=dict)     # colour frames without their depth
    warned: dict[str, int] = field(default_factory=dict)

    def skip(self, path, topic: str, reason: str) -> None:
        n = self.skipped.get(topic, 0) + 1
        self.skipped[topic] = n
        log.log(logging.WARNING if n <= 3 else logging.DEBUG, "%s: skipped a message on %s: %s", path, topic, reason)


def stamp_of(header_ns: int | None, log_time: int, cfg: StampConfig, topic: str, counters: Counters) -> int:
    """A record's stamp by its stream's stamp source; a zero header stamp falls back to the log time."""
    if cfg.source == "log" or header_ns is None:
        base = log_time
    elif header_ns == 0:
        counters.log_time_stamps[topic] = counters.log_time_stamps.get(topic, 0) + 1
        base = log_time
    else:
        base = header_ns
    stamp = base + cfg.offset_ns
    if stamp < 0:
        raise BadMessageError(f"stamp {base} ns with offset {cfg.offset_ms} ms is negative")
    return stamp


@dataclass
class _Pending:
    stamp_ns: int
    image: object
    topic: str


class CameraJoin:
    """Joins one camera's colour and depth images by nearest stamp within the tolerance."""

    def __init__(self, camera: str, rank: int, tolerance_ns: int, has_depth: bool):
        self.camera, self.rank, self.tolerance_ns, self.has_depth = camera, rank, tolerance_ns, has_depth
        self.colors: list[_Pending] = []
        self.depths: list[_Pending] = []

    @staticmethod
    def _take(pending: list[_Pending], stamp: int, tolerance: int) -> _Pending | None:
        best = min(pending, key=lambda p: abs(p.stamp_ns - stamp), default=None)
        if best is None or abs(best.stamp_ns - stamp) > tolerance:
            return None
        pending.remove(best)
        return best

    def color(self, item: _Pending) -> CameraFrame | None:
        if not self.has_depth:
            return CameraFrame(item.stamp_ns, self.camera, item.image)
        depth = self._take(self.depths, item.stamp_ns, self.tolerance_ns)
        if depth is None:
            self.colors.append(item)
            return None
        return self._frame(item, depth)

    def depth(self, item: _Pending) -> CameraFrame | None:
        color = self._take(self.colors, item.stamp_ns, self.tolerance_ns)
        if color is None:
            self.depths.append(item)
            return None
        return self._frame(color, item)

    def _frame(self, color: _Pending, depth: _Pending) -> CameraFrame:
        try:
            return CameraFrame(color.stamp_ns, self.camera, color.image, depth.image)
        except InputError as exc:
            raise BadMessageError(f"{depth.topic}: {exc}") from exc

    def expire(self, before_ns: int, counters: Counters) -> list[CameraFrame]:
        """Colour frames whose depth can no longer come (they go on without it); stale depth is dropped."""
        out = []
        for item in [c for c in self.colors if c.stamp_ns < before_ns]:
            self.colors.remove(item)
            counters.unpaired_color[item.topic] = counters.unpaired_color.get(item.topic, 0) + 1
            out.append(CameraFrame(item.stamp_ns, self.camera, item.image))
        self.depths = [d for d in self.depths if d.stamp_ns >= before_ns]
        return out


class StampOrder:
    """Records out in (stamp, rank, arrival) order, each released once no earlier one can still come."""

    def __init__(self, window_ns: int):
        self.window_ns = window_ns
        self.frontier = -(1 << 62)
        self._heap: list = []
        self._seq = itertools.count()

    def push(self, stamp: int, rank: int, record) -> None:
        self.frontier = max(self.frontier, stamp)
        heapq.heappush(self._heap, (stamp, rank, next(self._seq), record))

    def release(self, margin_ns: int = 0) -> Iterator:
        bound = self.frontier - self.window_ns - margin_ns
        while self._heap and self._heap[0][0] < bound:
            yield heapq.heappop(self._heap)[3]

    def flush(self) -> Iterator:
        while self._heap:
            yield heapq.heappop(self._heap)[3]


class Handlers:
    """Per bound topic, a function (message, log time) -> None that feeds the joins and the order."""

    def __init__(self, bag, order: StampOrder, counters: Counters):
        self.bag, self.order, self.counters = bag, order, counters
        self.map = bag.topic_map
        self.tree: TfTree = bag.static_tree()
        self.joins: dict[str, CameraJoin] = {}
        self.table: dict[str, Callable] = {}
        self._hand_frames: frozenset[str] = frozenset()
        self._setup()

    def _setup(self) -> None:
        m, bag = self.map, self.bag
        names = [c.name for c in bag.rig.cameras]
        for item in bag.inputs:
            if not item.ok:
                continue
            if item.role == "kinematics":
                self.table[item.topic] = self._joints if m.kinematics.source == "joint_states" else self._tf
            elif item.role == "tf_static":
                self.table.setdefault(item.topic, self._tf_static)
            elif item.role in ("color", "depth"):
                binding = m.cameras[item.sensor]
                if item.sensor not in self.joins:
                    depth_ok = any(i.ok and i.role == "depth" and i.sensor == item.sensor for i in bag.inputs)
                    self.joins[item.sensor] = CameraJoin(item.sensor, RANK_CAMERA + names.index(item.sensor),
                                                         round(binding.pair_tolerance_ms * 1e6), depth_ok)
                self.table[item.topic] = self._camera(item.sensor, item.role, binding)
            elif item.role == "gelsight":
                self.table[item.topic] = self._gelsight

    # ---------------------------------------------------------------- kinematics
    def _tf_static(self, msg, log_time: int, topic: str) -> None:
        for tr in msg.transforms:
            self.tree.set(tr.header.frame_id, tr.child_frame_id,
                          messages.matrix_from_transform(tr.transform.translation, tr.transform.rotation),
                          messages.stamp_ns(tr.header), static=True)

    def _tf(self, msg, log_time: int, topic: str) -> None:
        touched = set()
        for tr in msg.transforms:
            self.tree.set(tr.header.frame_id, tr.child_frame_id,
                          messages.matrix_from_transform(tr.transform.translation, tr.transform.rotation),
                          messages.stamp_ns(tr.header), static=False)
            touched.add(tr.child_frame_id)
        chain = self.bag.hand_lookup(self.tree)
        if chain is None or not (touched & chain.dynamic_frames):
            return                       # this message did not move the hand
        k = self.map.kinematics
        if chain.newest_ns is not None and chain.newest_ns - chain.oldest_ns > round(k.max_tf_age_ms * 1e6):
            raise BadMessageError(f"the {self.map.world_frame} -> {self.bag.hand_frame} chain mixes links "
                                  f"{(chain.newest_ns - chain.oldest_ns) / 1e6:.1f} ms apart")
        stamp = stamp_of(chain.newest_ns, log_time, k.stamp, topic, self.counters)
        self._robot(stamp, chain.a_T_b @ self.bag.tool_T_hand, np.zeros(6))

    def _joints(self, msg, log_time: int, topic: str) -> None:
        k = self.map.kinematics
        q = joints_by_name(list(msg.name), np.asarray(msg.position, dtype=np.float64), k.joint_names)
        if q is None:
            raise BadMessageError(f"joint_state lacks some of {list(k.joint_names)} (has {list(msg.name)})")
        stamp = stamp_of(messages.stamp_ns(msg.header), log_time, k.stamp, topic, self.counters)
        try:
            base_T_tool0 = self.bag.kinematics.fk(q)
        except ValueError as exc:
            raise BadMessageError(f"joint_state: {exc}") from exc
        self._robot(stamp, self.bag.world_T_base @ base_T_tool0 @ self.bag.tool_T_hand, q)

    def _robot(self, stamp: int, world_T_hand: np.ndarray, joints: np.ndarray) -> None:
        try:
            self.order.push(stamp, RANK_ROBOT, RobotState(stamp, world_T_hand, joints))
        except InputError as exc:
            raise BadMessageError(str(exc)) from exc

    # ---------------------------------------------------------------- images
    def _camera(self, camera: str, role: str, binding):
        cam = self.bag.rig.camera(camera)
        join = self.joins[camera]
        cfg = binding.color_stamp if role == "color" else binding.depth_stamp

        def handle(msg, log_time: int, topic: str) -> None:
            stamp = stamp_of(messages.stamp_ns(msg.header), log_time, cfg, topic, self.counters)
            what = f"{topic} at {stamp}"
            compressed = hasattr(msg, "format")
            if role == "color":
                image = messages.rgb_from_compressed(msg, what) if compressed else messages.rgb_from_image(msg, what)
            elif compressed:
                image = messages.depth_mm_from_compressed(msg, binding.depth_scale_mm, what)
            else:
                image = messages.depth_mm_from_image(msg, binding.depth_scale_mm, what)
            size = tuple(image.shape[:2])
            if size != (cam.height, cam.width):
                raise BadMessageError(f"{what}: image is {size[1]}x{size[0]}, camera {camera} is "
                                      f"{cam.width}x{cam.height}")
            item = _Pending(stamp, image, topic)
            frame = join.color(item) if role == "color" else join.depth(item)
            if frame is not None:
                self.order.push(frame.stamp_ns, join.rank, frame)

        return handle

    def _gelsight(self, msg, log_time: int, topic: str) -> None:
        gel = self.map.gelsight
        stamp = stamp_of(messages.stamp_ns(msg.header), log_time, gel.stamp, topic, self.counters)
        what = f"{topic} at {stamp}"
        if hasattr(msg, "format"):
            image = messages.rgb_from_compressed(msg, what)
            if isinstance(image, EncodedRGB):
                try:
                    image = image.decode()
                except InputError as exc:
                    raise BadMessageError(str(exc)) from exc
        else:
            if str(msg.encoding) == "passthrough":
                msg.encoding = "8UC3"       # an OpenCV frame published as is: BGR unless the map says rgb8
            image = messages.rgb_from_image(msg, what, bgr=None if gel.encoding == "auto" else gel.encoding == "bgr8")
        gs = self.bag.rig.gelsight
        if image.shape[:2] != (gs.height, gs.width):
            raise BadMessageError(f"{what}: image is {image.shape[1]}x{image.shape[0]}, the rig's GelSight is "
                                  f"{gs.width}x{gs.height}")
        try:
            self.order.push(stamp, RANK_GELSIGHT, GelSightFrame(stamp, image))
        except InputError as exc:
            raise BadMessageError(str(exc)) from exc

    # ---------------------------------------------------------------- the pass
    def expire(self) -> None:
        before = self.order.frontier - self.order.window_ns
        for join in self.joins.values():
            for frame in join.expire(before, self.counters):
                self.order.push(frame.stamp_ns, join.rank, frame)

    @property
    def margin_ns(self) -> int:
        """How far behind the window a joined frame may still be pushed: the widest pairing tolerance."""
        return max((j.tolerance_ns for j in self.joins.values()), default=0) + 1
