"""Synchronizing frames to robot states by timestamp.

Frames and robot states are stamped on arrival with one host clock. A frame's hand pose is the robot
pose interpolated at the frame's stamp (linear in translation, geodesic in rotation), and only when the
stamp lies inside the buffered states with a gap no wider than ``max_gap_ns``.
"""

from __future__ import annotations

import bisect
from collections import deque

import numpy as np

from vtloc.frontends.core import poses
from vtloc.frontends.core.records import RobotState


class StateBuffer:
    """A bounded, time-ordered buffer of robot states with pose interpolation."""

    def __init__(self, maxlen: int = 2000, max_gap_ns: int = 50_000_000):
        self.states: deque[RobotState] = deque(maxlen=maxlen)
        self.max_gap_ns = max_gap_ns
        self.out_of_order = 0

    def add(self, state: RobotState) -> None:
        if self.states and state.stamp_ns <= self.states[-1].stamp_ns:
            self.out_of_order += 1  # a late or repeated state is dropped, not inserted out of order
            return
        self.states.append(state)

    def pose_at(self, stamp_ns: int) -> np.ndarray | None:
        """``world_T_hand`` at ``stamp_ns``, or None when it cannot be interpolated reliably."""
        if not self.states:
            return None
        stamps = [s.stamp_ns for s in self.states]
        i = bisect.bisect_left(stamps, stamp_ns)
        if i < len(stamps) and stamps[i] == stamp_ns:
            return self.states[i].world_T_hand.copy()
        if i == 0 or i == len(stamps):
            return None
        a, b = self.states[i - 1], self.states[i]
        if b.stamp_ns - a.stamp_ns > self.max_gap_ns:
            return None
        w = (stamp_ns - a.stamp_ns) / (b.stamp_ns - a.stamp_ns)
        Ta, Tb = a.world_T_hand, b.world_T_hand
        rel = poses.matrix_to_rotvec(Ta[:3, :3].T @ Tb[:3, :3])
        out = np.eye(4)
        out[:3, :3] = Ta[:3, :3] @ poses.rotvec_to_matrix(w * rel)
        out[:3, 3] = (1 - w) * Ta[:3, 3] + w * Tb[:3, 3]
        return out


class StampOrder:
    """Releases records in stamp order, so that the live pipeline sees exactly what a replay of the log sees.

    Frames are stamped on arrival in their reader threads, robot states when the session reads them, with
    one host clock. The session pushes a state, then the frames drained after it (all frames stamped
    before the state have arrived by then), then calls ``release()``: every record up to the newest state
    comes out in stamp order; a newer frame waits for the next state. Records of equal stamps keep their
    push order. The log is written in this order with the stamp as log time, so a replay feeds the
    estimator the same sequence. A reader thread can be held off the GIL between stamping a frame and
    queueing it, so a frame may be drained after a newer state was released: ``holdback_ns`` keeps the
    newest records back that long. A record older than one already released is released at once and
    counted in ``late``.
    """

    def __init__(self, holdback_ns: int = 0):
        self.holdback_ns = int(holdback_ns)
        self._pending: list[tuple[int, int, object]] = []
        self._count = 0
        self.newest_state_ns: int | None = None
        self.late = 0
        self._released_ns = -1

    def push(self, record) -> None:
        self._count += 1
        bisect.insort(self._pending, (record.stamp_ns, self._count, record))  # the count breaks stamp ties
        if isinstance(record, RobotState):
            newest = self.newest_state_ns
            self.newest_state_ns = record.stamp_ns if newest is None else max(newest, record.stamp_ns)

    def release(self) -> list:
        """The held records up to the newest robot state, in stamp order."""
        if self.newest_state_ns is None:
            return []
        horizon = self.newest_state_ns - self.holdback_ns
        return self._take(bisect.bisect_right([e[0] for e in self._pending], horizon))

    def flush(self) -> list:
        """Everything still held (at the end of a session)."""
        return self._take(len(self._pending))

    def _take(self, n: int) -> list:
        out, self._pending = self._pending[:n], self._pending[n:]
        for stamp, _, _ in out:
            if stamp < self._released_ns:
                self.late += 1
            self._released_ns = max(self._released_ns, stamp)
        return [r for _, _, r in out]
