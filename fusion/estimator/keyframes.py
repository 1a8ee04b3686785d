"""Keyframes of the hand pose and where a measurement's stamp attaches to them.

Robot states arrive in time order. One becomes a keyframe after enough travel (or rotation) since the
last; all are buffered (``state_buffer.StateBuffer``), so the FK pose at any measurement stamp can be interpolated
(linear in translation, geodesic in rotation), or extrapolated at constant velocity a few ms past the
newest state. A measurement is then placed:
- at a keyframe, when the stamps agree within the tolerance;
- on a new keyframe at its stamp (promoted), when it is newer than the last keyframe;
- at the nearest keyframe with the FK offset between the two, when it is older;
- nowhere (with the reason), when the FK there is unknown or its keyframe left the fixed lag.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import gtsam
import numpy as np

from vtloc.frontends.core.poses import inverse, matrix_to_rotvec, rotation_angle, rotvec_to_matrix
from vtloc.frontends.core.records import RobotState
from vtloc.fusion.estimator.state_buffer import StateBuffer

OBJ_KEY = gtsam.symbol("o", 0)     # the static object pose, world_T_obj


def hand_key(index: int) -> int:
    return gtsam.symbol("x", index)


@dataclass
class Keyframe:
    index: int
    stamp_ns: int
    world_T_hand_fk: np.ndarray

    @property
    def key(self) -> int:
        return hand_key(self.index)


@dataclass
class Placement:
    """Where a measurement goes: a keyframe and the FK offset to the measurement's own stamp.

    With ``promote_fk`` set, the caller must first create a keyframe at ``stamp_ns`` with that FK pose.
    """

    keyframe: Keyframe | None
    hand_kf_T_hand: np.ndarray
    stamp_ns: int = 0
    promote_fk: np.ndarray | None = None


class KeyframeTrack:
    def __init__(self, travel_m: float, rotation_deg: float, stamp_tolerance_ns: int, buffer_size: int,
                 max_gap_ns: int, max_extrapolation_ns: int):
        self.travel_m = travel_m
        self.rotation_deg = rotation_deg
        self.tolerance_ns = stamp_tolerance_ns
        self.max_extrapolation_ns = max_extrapolation_ns
        self.keyframes: list[Keyframe] = []
        self.first_live = 0                     # keyframes before this one were marginalized
        self._stamps: list[int] = []
        self._buffer = StateBuffer(maxlen=buffer_size, max_gap_ns=max_gap_ns)

    def __len__(self) -> int:
        return len(self.keyframes)

    @property
    def live_count(self) -> int:
        return len(self.keyframes) - self.first_live

    def buffer_state(self, stamp_ns: int, world_T_hand_fk: np.ndarray) -> str | None:
        """Remember a robot state; returns the reason when it is refused (out of order)."""
        states = self._buffer.states
        if states and stamp_ns <= states[-1].stamp_ns:
            return "out of order or duplicate stamp"
        self._buffer.add(RobotState(stamp_ns, world_T_hand_fk))
        return None

    def wants_keyframe(self, world_T_hand_fk: np.ndarray) -> bool:
        """True for the first state, or after keyframe_travel_m / keyframe_rotation_deg since the last."""
        if not self.keyframes:
            return True
        delta = inverse(self.keyframes[-1].world_T_hand_fk) @ world_T_hand_fk
        turn = np.degrees(rotation_angle(delta[:3, :3]))   # per robot state (125 Hz): no SciPy call
        return bool(np.linalg.norm(delta[:3, 3]) >= self.travel_m or turn >= self.rotation_deg)

    def append(self, stamp_ns: int, world_T_hand_fk: np.ndarray) -> Keyframe:
        kf = Keyframe(len(self.keyframes), stamp_ns, world_T_hand_fk)
        self.keyframes.append(kf)
        self._stamps.append(stamp_ns)
        return kf

    def locate(self, stamp_ns: int) -> Placement | str:
        """The placement of a measurement at ``stamp_ns``, or the reason there is none."""
        j = None
        if self._stamps:
            i = bisect.bisect_left(self._stamps, stamp_ns)
            j = min((k for k in (i - 1, i) if 0 <= k < len(self._stamps)),
                    key=lambda k: abs(self._stamps[k] - stamp_ns))
            if abs(self._stamps[j] - stamp_ns) <= self.tolerance_ns:
                return self._live(j, stamp_ns) or Placement(self.keyframes[j], np.eye(4), stamp_ns)
        state = self.fk_at(stamp_ns)
        if state is None:
            return f"no forward kinematics at stamp {stamp_ns}: not bracketed by buffered robot states"
        if j is None or stamp_ns > self._stamps[-1]:
            return Placement(None, np.eye(4), stamp_ns, promote_fk=state)
        kf = self.keyframes[j]
        return self._live(j, stamp_ns) or Placement(kf, inverse(kf.world_T_hand_fk) @ state, stamp_ns)

    def _live(self, j: int, stamp_ns: int) -> str | None:
        if j < self.first_live:
            return f"keyframe {j} near stamp {stamp_ns} is already marginalized (older than the fixed lag)"
        return None

    def fk_window(self, lo_ns: int, hi_ns: int) -> tuple[list[int], list[np.ndarray]] | None:
        """The buffered states that cover [lo_ns, hi_ns] (one on each side where there is one; the span is cut
        at the oldest and newest buffered states, past which the caller extrapolates), or None before any."""
        states = list(self._buffer.states)
        if not states:
            return None
        stamps = [s.stamp_ns for s in states]
        i0 = max(0, bisect.bisect_right(stamps, lo_ns) - 1)
        i1 = min(len(states), bisect.bisect_left(stamps, hi_ns) + 1)
        if i1 - i0 < 2:
            i0 = max(0, min(i0, i1 - 2))
        return stamps[i0:i1], [states[i].world_T_hand for i in range(i0, i1)]

    def fk_at(self, stamp_ns: int) -> np.ndarray | None:
        """FK ``world_T_hand`` at a stamp: interpolated, or extrapolated just past the newest state."""
        pose = self._buffer.pose_at(stamp_ns)
        states = self._buffer.states
        if pose is not None or len(states) < 2:
            return pose
        a, b = states[-2], states[-1]
        ahead = stamp_ns - b.stamp_ns
        if not 0 < ahead <= self.max_extrapolation_ns:
            return None
        # constant velocity from the last two states: the camera frame came before the next robot state
        w = ahead / (b.stamp_ns - a.stamp_ns)
        Ta, Tb = a.world_T_hand, b.world_T_hand
        out = np.eye(4)
        out[:3, :3] = Tb[:3, :3] @ rotvec_to_matrix(w * matrix_to_rotvec(Ta[:3, :3].T @ Tb[:3, :3]))
        out[:3, 3] = Tb[:3, 3] + w * (Tb[:3, 3] - Ta[:3, 3])
        return out
