"""Which frame pairs get a POE heading, and, in replay, those headings computed ahead on worker threads.

The pipeline takes an improved-POE heading per camera between an anchor frame and the first frame
``heading_every_m`` of camera travel (by forward kinematics) away from it; that frame becomes the next
anchor (``HeadingSchedule``). The choice depends on the records alone, never on an estimate, so a replay
can make it before the pipeline sees the records: ``HeadingsAhead`` watches the records on the reader's
thread, runs the same schedule and computes the headings on worker threads (flow and RANSAC release the
GIL; a worker per core, at most 4, as the headings are independent). The
pipeline then takes the finished heading instead of computing it. The heading is the same either way
(the RANSAC generator is seeded per pair), so the estimate does not change, only the wall time.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.core.measurements import Heading
from vtloc.frontends.core.records import CameraFrame, RobotState
from vtloc.frontends.core.rig import CameraConfig, RigConfig
from vtloc.fusion.pipeline.streams import StreamCheck

log = logging.getLogger(__name__)

TABLE_NORMAL_WORLD = np.array([0.0, 0.0, 1.0])


class HeadingSchedule:
    """Per camera: the anchor frame, and which new frame pairs with it."""

    def __init__(self, every_m: float):
        self.every_m = float(every_m)
        self._anchor: dict[str, tuple[CameraFrame, np.ndarray]] = {}

    def offer(self, frame: CameraFrame, world_T_cam: np.ndarray) -> tuple[CameraFrame, np.ndarray] | None:
        """The (anchor frame, its ``world_T_cam``) to take a heading from ``frame`` with, or None."""
        held = self._anchor.get(frame.camera_id)
        if held is not None and held[0].shape != frame.shape:
            held = None                          # the image size changed: start again from this frame
        if held is None:
            self._anchor[frame.camera_id] = (frame, world_T_cam)
            return None
        if np.linalg.norm(world_T_cam[:3, 3] - held[1][:3, 3]) < self.every_m:
            return None
        self._anchor[frame.camera_id] = (frame, world_T_cam)
        return held


def compute_heading(prev: CameraFrame, frame: CameraFrame, cam: CameraConfig, world_T_cam0: np.ndarray,
                    method: str = "improved") -> Heading:
    """The POE between two frames of ``cam``: the improved one (with the table normal from the first
    frame's FK) or the paper's Algorithm 1 (``method="paper"``; its rotation noise is the pipeline's to add)."""
    from vtloc.frontends.poe.improved import METHOD, estimate_poe_improved

    normal_cam0 = world_T_cam0[:3, :3].T @ TABLE_NORMAL_WORLD
    try:
        rgb0, rgb1 = prev.rgb, frame.rgb          # a replayed frame is decoded here, on first use
    except InputError as exc:
        return Heading.invalid(prev.stamp_ns, frame.stamp_ns, cam.name, method, str(exc))
    if method == "paper":
        from vtloc.frontends.poe.paper import estimate_poe_paper

        return estimate_poe_paper(rgb0, rgb1, stamp0_ns=prev.stamp_ns, stamp1_ns=frame.stamp_ns, camera_id=cam.name)
    if method != METHOD:
        raise ValueError(f"POE method must be 'paper' or 'improved', got {method!r}")
    return estimate_poe_improved(
        rgb0, rgb1, cam.K, stamp0_ns=prev.stamp_ns, stamp1_ns=frame.stamp_ns, camera_id=cam.name,
        table_normal_cam0=normal_cam0, dist_coeffs=cam.dist_coeffs)   # the normal is known: no depth needed


def default_workers() -> int:
    """Heading workers for this machine: one per core, at most 4. The pipeline thread spends much of a
    replay waiting for headings, so a worker per core keeps the cores busy: on the 2-core bench log, 2
    workers gave RTF 1.50 / 1.29 / 1.47 against 1.29 / 1.28 / 1.37 for 1 (alternating runs)."""
    return max(1, min(4, os.cpu_count() or 1))


class HeadingsAhead:
    """Replays the pipeline's heading schedule on records before the pipeline gets them (``watch``) and
    computes the headings on worker threads; ``take`` hands one over (waiting for it if needed)."""

    def __init__(self, rig: RigConfig, every_m: float, workers: int | None = None, method: str = "improved"):
        self.rig = rig
        self.method = method
        self._streams = StreamCheck(rig)      # the same order filter as the pipeline's
        self._schedule = HeadingSchedule(every_m)
        self._fk: np.ndarray | None = None
        self.workers = default_workers() if workers is None else int(workers)
        if self.workers < 1:
            raise ValueError(f"HeadingsAhead: workers must be at least 1, got {workers}")
        self._pool = ThreadPoolExecutor(self.workers, thread_name_prefix="vtloc-poe")
        self._futures: dict[tuple[str, int, int], Future] = {}
        self._lock = threading.Lock()
        self.worker_ms: list[float] = []
        self.missed = 0

    def watch(self, records):
        """Pass ``records`` through unchanged, scheduling the headings they will trigger."""
        for record in records:
            self._see(record)
            yield record

    def _see(self, record) -> None:
        # mirrors Pipeline.consume up to its heading: order filter, FK from robot states, known camera
        if not self._streams.accept(record):
            return
        if isinstance(record, RobotState):
            self._fk = record.world_T_hand
            return
        if not isinstance(record, CameraFrame) or self._fk is None:
            return
        try:
            cam = self.rig.camera(record.camera_id)
        except KeyError:
            return
        world_T_cam = self._fk @ cam.hand_T_cam.matrix()
        pair = self._schedule.offer(record, world_T_cam)
        if pair is not None:
            prev, prev_T = pair
            key = (cam.name, int(prev.stamp_ns), int(record.stamp_ns))
            with self._lock:
                self._futures[key] = self._pool.submit(self._compute, prev, record, cam, prev_T)

    def _compute(self, prev, frame, cam, world_T_cam0) -> Heading:
        t0 = time.perf_counter()
        heading = compute_heading(prev, frame, cam, world_T_cam0, self.method)
        self.worker_ms.append(1e3 * (time.perf_counter() - t0))
        return heading

    def take(self, camera_id: str, stamp0_ns: int, stamp1_ns: int) -> Heading | None:
        """The heading computed ahead for this pair, or None when it was not scheduled."""
        with self._lock:
            future = self._futures.pop((camera_id, int(stamp0_ns), int(stamp1_ns)), None)
        if future is None:
            self.missed += 1
            return None
        return future.result()

    def close(self) -> None:
        with self._lock:
            pending, self._futures = list(self._futures.values()), {}
        for f in pending:
            f.cancel()
        self._pool.shutdown(wait=True, cancel_futures=True)
        if pending:
            log.debug("%d headings computed ahead were never taken", len(pending))
