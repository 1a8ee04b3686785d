"""A calibration session as the calibrations need it: the robot's forward kinematics over time, the
board detections of each camera's frames, and the stretches where the hand stood still.

``read_board_session`` streams a log once (a vtloc log or one from another recorder: colour on
``/cam/<id>/color``, hand poses on ``/robot/world_T_hand``), detects the board in every frame of the
cameras asked for, and notes when the GelSight touched something (a loaded wrist is not where its
kinematics say). ``still_holds`` finds where forward kinematics stood still; ``assign_to_holds`` keeps the
frames exposed inside one, whatever the stream's latency within the window it may have: a frame stamped
t was exposed somewhere in [t − latency_hi, t − latency_lo].

A recorder that logs one hand pose per station (no stream of states) has no stills to find: each pose
is then a hold of its own, and the frames stamped near it (within the latency window) are its views.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.core.poses import rotation_angle
from vtloc.frontends.core.records import CameraFrame, GelSightFrame, RobotState
from vtloc.frontends.core.rig import RigConfig
from vtloc.fusion.calibrate.board import BoardDetector, Detection
from vtloc.fusion.calibrate.contacts import CONTACT_AREA_PX, contact_area_px
from vtloc.fusion.log.reader import LogReader

log = logging.getLogger(__name__)

STILL_STEP_M = 2e-6          # between consecutive states: under this (and STILL_STEP_RAD) the hand stands still
STILL_STEP_RAD = 2e-5
MIN_HOLD_S = 0.1
SPARSE_STATE_PERIOD_S = 0.2  # states further apart than this (median) come from a per-station recorder
JITTER_MARGIN_NS = 10_000_000


@dataclass
class StillHold:
    """A stretch [start_ns, end_ns] in which forward kinematics stood at ``world_T_hand``."""

    index: int
    start_ns: int
    end_ns: int
    world_T_hand: np.ndarray


@dataclass
class BoardSession:
    """What a log holds for the board calibrations."""

    path: str
    rig: RigConfig | None                      # the log's own rig, if it records one
    metadata: dict
    robot_stamps_ns: np.ndarray                # N, increasing
    robot_poses: np.ndarray                    # N×4×4 forward kinematics
    detections: dict[str, list[Detection]] = field(default_factory=dict)
    frames: dict[str, int] = field(default_factory=dict)     # frames seen per camera
    undecodable: dict[str, int] = field(default_factory=dict)
    gel_stamps_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))   # every GelSight frame
    gel_areas_px: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))    # its contact area

    @property
    def contact_stamps_ns(self) -> np.ndarray:
        """The GelSight frames in contact."""
        return self.gel_stamps_ns[self.gel_areas_px > CONTACT_AREA_PX]


def read_board_session(path: str | Path, detector: BoardDetector, cameras: list[str],
                       progress: Callable[[int], None] | None = None) -> BoardSession:
    """Robot states and the board detections of the named cameras' frames, in one pass over the log."""
    stamps, poses, gel = [], [], []
    gel_background = None
    detections: dict[str, list[Detection]] = {c: [] for c in cameras}
    frames = dict.fromkeys(cameras, 0)
    bad = dict.fromkeys(cameras, 0)
    with LogReader(path) as reader:
        for record in reader.records():
            if isinstance(record, RobotState):
                if stamps and record.stamp_ns <= stamps[-1]:
                    continue   # a repeated or reordered state adds nothing
                stamps.append(record.stamp_ns)
                poses.append(record.world_T_hand)
            elif isinstance(record, CameraFrame) and record.camera_id in detections:
                frames[record.camera_id] += 1
                try:
                    rgb = record.rgb
                except InputError as exc:
                    bad[record.camera_id] += 1
                    log.debug("%s", exc)
                    continue
                found = detector.detect(rgb, record.stamp_ns, record.camera_id)
                if found is not None:
                    detections[record.camera_id].append(found)
                if progress is not None:
                    progress(1)
            elif isinstance(record, GelSightFrame):
                if gel_background is None:   # the first frame: the gel touches nothing yet
                    gel_background = record.image
                gel.append((record.stamp_ns, contact_area_px(record.image, gel_background)))
        session = BoardSession(str(path), reader.rig, dict(reader.metadata), np.asarray(stamps, dtype=np.int64),
                               np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4), detections, frames, bad,
                               *(np.asarray(v, dtype=np.int64) for v in (zip(*gel) if gel else ([], []))))
    if len(session.robot_stamps_ns) == 0:
        raise InputError(f"{path}: no robot states (neither /robot/state nor /robot/world_T_hand)")
    return session


def still_holds(stamps_ns: np.ndarray, poses: np.ndarray, min_hold_s: float = MIN_HOLD_S) -> list[StillHold]:
    """The stretches where forward kinematics stood still (or, for a per-station recorder, every pose)."""
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    if len(stamps_ns) == 1 or np.median(np.diff(stamps_ns)) > SPARSE_STATE_PERIOD_S * 1e9:
        return [StillHold(i, int(t), int(t), poses[i]) for i, t in enumerate(stamps_ns)]
    step = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    turn = np.array([rotation_angle(a[:3, :3].T @ b[:3, :3]) for a, b in itertools.pairwise(poses)])
    still = (step < STILL_STEP_M) & (turn < STILL_STEP_RAD)
    holds, i, n = [], 0, len(still)
    while i < n:
        if not still[i]:
            i += 1
            continue
        j = i
        while j < n and still[j]:
            j += 1
        t0, t1 = int(stamps_ns[i]), int(stamps_ns[j])
        if (t1 - t0) / 1e9 >= min_hold_s:
            holds.append(StillHold(len(holds), t0, t1, poses[(i + j) // 2]))
        i = j
    return holds


def latency_window_ns(latency_ms: float, sigma_ms: float, override_max_ms: float | None = None) -> tuple[int, int]:
    """How late a stream's stamps may be, [lo, hi] in ns: the rig's latency ± 3σ (never negative)."""
    if override_max_ms is not None:
        return 0, round(1e6 * override_max_ms)
    lo = max(0.0, latency_ms - 3 * sigma_ms)
    return round(1e6 * lo), round(1e6 * max(latency_ms + 3 * sigma_ms, lo))


def assign_to_holds(detections: list[Detection], holds: list[StillHold],
                    window_ns: tuple[int, int]) -> dict[int, list[Detection]]:
    """The detections exposed inside a hold, by the hold's index, whatever their latency in the window
    (``holds`` in time order)."""
    if not holds:
        return {}
    lo, hi = window_ns
    sparse = all(h.start_ns == h.end_ns for h in holds)
    starts = np.array([h.start_ns for h in holds], dtype=np.int64)
    out: dict[int, list[Detection]] = {}
    for d in detections:
        first, last = d.stamp_ns - hi - JITTER_MARGIN_NS, d.stamp_ns - lo + JITTER_MARGIN_NS
        if sparse:   # the pose nearest the exposure, if the window reaches it
            k = int(np.argmin(np.abs(starts - (d.stamp_ns - (lo + hi) // 2))))
            if first - JITTER_MARGIN_NS <= holds[k].start_ns <= last + JITTER_MARGIN_NS:
                out.setdefault(holds[k].index, []).append(d)
            continue
        k = int(np.searchsorted(starts, first, side="right")) - 1
        if k >= 0 and holds[k].start_ns <= first and last <= holds[k].end_ns:
            out.setdefault(holds[k].index, []).append(d)
    return out
