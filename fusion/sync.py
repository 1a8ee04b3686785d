"""Synchronizing frames to robot states by timestamp (DESIGN §8.3).

Frames and robot states are stamped on arrival with one host clock. A frame's hand pose is the robot
pose interpolated at the frame's stamp (linear in translation, geodesic in rotation), and only when the
stamp lies inside the buffered states with a gap no wider than ``max_gap_ns``.
"""

from __future__ import annotations

import bisect
from collections import deque

import numpy as np

from vtloc.frontends import poses
from vtloc.frontends.records import RobotState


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
