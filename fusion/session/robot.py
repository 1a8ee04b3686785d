"""The online session: drive the arm through ur-rtde, read the sensors, estimate, servo, record.

``OnlineSession.run()`` moves to the approach start above the goal, descends along a planned path of
waypoints (``moveL`` per waypoint, checked by the safety limits before sending), corrects the goal at the
correction waypoints from the fused object estimate, then touches: a guarded descent in small steps, each
one reached and then checked on a fresh GelSight frame (or the TCP force), so the overshoot past first
contact is at most one step whatever the loop rate; then a press of the configured depth and a lift-off.
Every way out (an exception, Ctrl-C, SIGTERM, a lost or stale connection, a protective stop) stops the
arm first, then flushes the log.

Records go through one path: ``StampOrder`` (stamp order, as a replay reads the log) -> the MCAP log ->
the estimation pipeline, which runs on its own thread (``PipelineWorker``) so the control loop is never
stalled by a frontend. The live pipeline therefore sees the log's exact sequence, and the live final
estimate matches ``vtloc replay`` of the log.

With ``sensors`` (``sim.world.online_sensors.OnlineSensors``) the frames are rendered from a ``SimWorld`` at the
true hand pose that the controller simulator publishes, at the robot state's stamp. Rendering is the sim
loop's main cost, so the sim cameras are not rendered during the touch or while waiting for an estimate
(at a few cm the object is inside the cameras' minimum range: neither edges nor POE would use them).
With ``cameras`` (``robot.cameras.FrameReader``s) real frames are drained from their reader threads.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from vtloc.frontends.core.records import CameraFrame, GelSightFrame, GroundTruth
from vtloc.frontends.core.rig import RigConfig
from vtloc.fusion.estimator.state_buffer import StampOrder
from vtloc.fusion.pipeline.worker import PipelineWorker
from vtloc.fusion.robot.driver import RobotDriver
from vtloc.fusion.robot.safety import ContactMonitor, StopGuard, exit_code
from vtloc.fusion.robot.watchdog import Heartbeat, cancel_backstop
from vtloc.fusion.session.servo import LATE_REPLAN_MAX_MOVE_M, final_replans, late_replan_move

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class OnlineSettings:
    approach_height_m: float = 0.6     # start this far above the goal
    waypoints: int = 100
    corrections_at: tuple[int, ...] = (40, 80, *final_replans(100))   # the paper's two, and vtloc's late one
    late_after: int = 80               # corrections after this only refine the goal: a bigger move than
                                       # servo.LATE_REPLAN_MAX_MOVE_M is the estimate turning, refused
    speed_mps: float = 0.1
    accel_mps2: float = 0.5
    standoff_mm: float = 4.0           # the last waypoint stops this far above the expected contact
    touch_speed_mps: float = 0.004
    touch_step_mm: float = 0.5         # guarded descent: the most the hand can pass first contact
    press_depth_mm: float = 1.0
    max_touch_travel_mm: float = 25.0
    settled_frames: int = 3            # GelSight frames at full press
    contact_margin_dn: float = 6.0     # contact: departure above the noise floor of two no-contact frames
    reach_tolerance_m: float = 5e-4
    touch_reach_tolerance_m: float = 5e-5
    waypoint_timeout_s: float = 20.0
    min_confidence_mm: float = 5.0     # replan from the fused estimate only when its position std is below
    correction_wait_s: float = 120.0   # wait this long at most for the pipeline to catch up before a correction
    gel_wait_s: float = 1.0            # a touch step waits this long at most for a fresh real GelSight frame
    poll_period_s: float = 0.008       # read the robot no faster than its 125 Hz stream
    holdback_s: float = 0.2            # records are released in stamp order this long after a newer state
    threaded: bool = True              # the pipeline on its own thread (False: inline, for debugging)
    exit_deadline_s: float | None = None  # on an error, end the process this long after the stop (the CLI)


# The control loop polls every few ms, and a sim camera render takes about a second on a loaded machine:
# a loop that has not come back in this long is stuck (see OnlineSession._heartbeat).
STALL_EXIT_S = 10.0


@dataclass
class OnlineResult:
    estimates: dict
    log_path: str
    waypoints_done: int
    touched: bool
    goal_history: list[list[float]] = field(default_factory=list)
    truth_world_T_obj: np.ndarray | None = None
    loop: dict = field(default_factory=dict)


def _exit_with(cause: BaseException) -> None:
    import os

    cancel_backstop()
    os.write(2, f"vtloc: online session: {cause}\n".encode(errors="replace"))
    os._exit(exit_code(cause))


def _position_std_mm(estimate) -> float:
    """The largest 1σ of the estimate's translation (mm): how far the object may still be off."""
    return 1e3 * float(np.sqrt(np.max(np.linalg.eigvalsh(estimate.cov[3:, 3:]))))


def as_logged(frame: CameraFrame, color_encoding: str, jpeg_quality: int) -> CameraFrame:
    """The frame as a replay will read it from the log: colour through the log's JPEG round trip.

    The live pipeline must see what the log holds, or the live estimate and a replay's drift apart (by
    0.6 mm and 0.5 deg on the end-to-end test, through the edge solves and the touch gate)."""
    if color_encoding != "jpeg":
        return frame
    import cv2

    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    if not ok:
        return frame
    rgb = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    return CameraFrame(frame.stamp_ns, frame.camera_id, rgb, frame.depth_mm)


def _hand_down(position) -> np.ndarray:
    from vtloc.frontends.core.poses import vertical_hand_pose

    return vertical_hand_pose(np.asarray(position, dtype=np.float64))


class OnlineSession:
    def __init__(self, driver: RobotDriver, writer, pipeline, rig: RigConfig, goal_world_xyz, contact_point_obj,
                 *, sensors=None, world=None, cameras: Sequence = (), settings: OnlineSettings = OnlineSettings(),
                 status: Callable[[str], None] | None = None,
                 on_stuck: Callable[[BaseException], None] | None = None):
        self.driver = driver
        self.on_stuck = on_stuck         # ends the process when the way out blocks (with exit_deadline_s)
        self._guard: StopGuard | None = None
        self._heart: Heartbeat | None = None
        self.writer = writer
        self.pipeline = pipeline
        self.rig = rig
        self.goal = np.asarray(goal_world_xyz, dtype=np.float64)
        self.contact_point_obj = np.asarray(contact_point_obj, dtype=np.float64)
        self.sensors = sensors           # OnlineSensors (sim) or None
        self.world = world               # the SimWorld behind the sensors, for ground truth
        self.cameras = list(cameras)     # FrameReaders of real cameras and the GelSight
        self.settings = settings
        self.status = status or (lambda line: None)
        self.order = StampOrder(int(settings.holdback_s * 1e9))
        self.worker: PipelineWorker | None = None
        self._last_status = 0.0
        self._last_poll = 0.0
        self._last_stamp = 0
        self._waypoint = 0
        self._contact: ContactMonitor | None = None
        self._gel_stamp = -1             # stamp of the newest GelSight frame seen
        self.touched = False
        self.goal_history = [self.goal.tolist()]
        self.polls = 0
        self._t_start = self._t_motion_end = None
        self._polls_motion = 0
        self._polls_at_status = 0

    # ----------------------------------------------------------------------------------------- running
    def run(self) -> OnlineResult:
        self._t_start = time.monotonic()
        if self.settings.threaded:
            self.worker = PipelineWorker(self.pipeline)
        try:
            self._guard = StopGuard(self.driver.stop, self._flush, exit_deadline_s=self.settings.exit_deadline_s,
                                    on_deadline=self.on_stuck)
            if self.settings.exit_deadline_s is not None:
                self._heart = Heartbeat(STALL_EXIT_S, self._stalled)
            with self._guard:
                self._poll()
                s = self.settings
                start = self.goal + np.array([0.0, 0.0, s.approach_height_m])
                self._move_to(_hand_down(start), s.speed_mps)
                path = self._plan(start, 1)
                k = 1
                while k <= s.waypoints:
                    self._waypoint = k
                    self._move_to(path[k - 1], s.speed_mps)
                    if k in s.corrections_at and self._correct_goal():
                        path = self._plan(path[k - 1][:3, 3], k + 1)
                    k += 1
                self._touch()
                self._t_motion_end, self._polls_motion = time.monotonic(), self.polls
                for reader in self.cameras:   # the session's frames end here: the last ones go to the log
                    reader.stop()
                self._drain_readers()
                self._emit(self.order.flush())
                if self.worker is not None:
                    self.worker.wait(tick=lambda: (self._heartbeat(), self.driver.check_connection()))
                if self._heart is not None:
                    self._heart.stop()                          # the final solve may take its time
                estimates = self.pipeline.finish()
                fused = estimates.get("fused") or next(iter(estimates.values()))
                self.writer.write_estimate(self._last_stamp + 1, fused.world_T_obj, fused.cov,
                                           {"final": True, "mode": fused.mode, "constrained": fused.constrained})
        finally:
            if self._heart is not None:
                self._heart.stop()
            if self.worker is not None:
                self.worker.close(drain=False)
        truth = None if self.world is None else self.world.world_T_obj
        return OnlineResult(estimates, str(getattr(self.writer, "path", "")), self._waypoint, self.touched,
                            self.goal_history, truth, self.loop_stats())

    def _heartbeat(self) -> None:
        """With ``exit_deadline_s`` (the CLI): the control loop is alive. One that does not come back here
        within ``STALL_EXIT_S`` is blocked in a client call that raises nothing (see ``_stalled``)."""
        if self._heart is not None:
            self._heart.beat()

    def _stalled(self) -> None:
        """On the heartbeat's thread, the main one being stuck in a client call: stop the arm, finish the log
        (marked partial) and end the process through ``on_stuck``."""
        from vtloc.frontends.core.errors import ConnectionLostError

        cause = ConnectionLostError(f"the robot at {self.driver.host} stopped answering: the control loop has "
                                    f"been blocked in a robot call for {STALL_EXIT_S:.0f} s")
        self._guard.cause = cause
        self._guard.stop_motion()
        try:
            self._flush()
        except Exception as exc:
            log.error("flushing the log failed: %s", exc)
        (self.on_stuck or _exit_with)(cause)

    def loop_stats(self) -> dict:
        """How fast the control loop ran (from the start to the lift-off) and how far the pipeline fell
        behind it."""
        now = time.monotonic()
        t0 = self._t_start or now
        motion_s = (self._t_motion_end or now) - t0
        polls = self._polls_motion if self._t_motion_end else self.polls
        readers = {r.name: r.stats() for r in self.cameras}
        return {"polls": polls, "wall_s": motion_s, "loop_hz": polls / motion_s if motion_s > 0 else None,
                "session_wall_s": now - t0,
                "max_backlog": None if self.worker is None else self.worker.max_backlog,
                "late_records": self.order.late, "readers": readers}

    def _flush(self) -> None:
        """On every way out: what is still held goes to the log (not to the pipeline), then the log closes,
        marked partial with the cause when the session ended early."""
        cause = None if self._guard is None else self._guard.cause
        try:
            for record in self.order.flush():
                self.writer.write(record)
        finally:
            if cause is None:
                self.writer.close()
            else:
                self.writer.close(partial={"reason": f"the online session ended early: {cause}",
                                           "waypoint": str(self._waypoint)})

    def _end_position(self) -> np.ndarray:
        return self.goal + np.array([0.0, 0.0, self.settings.standoff_mm / 1000.0])

    def _plan(self, from_xyz, first_waypoint: int) -> list[np.ndarray]:
        """Hand poses for waypoints first..N on a straight line from ``from_xyz`` to above the goal; the
        entries before ``first_waypoint`` are placeholders, so ``path[k - 1]`` is waypoint k."""
        n = self.settings.waypoints
        end = self._end_position()
        remaining = n - first_waypoint + 1
        line = [np.asarray(from_xyz) + (end - from_xyz) * (i / remaining) for i in range(1, remaining + 1)]
        return [None] * (first_waypoint - 1) + [_hand_down(p) for p in line]

    def _correct_goal(self) -> bool:
        """Aim at the contact point of the fused estimate when it is confident enough; True if moved.

        The pipeline first catches up with everything recorded so far (the arm holds at the waypoint)."""
        if self.worker is not None:
            t0 = time.monotonic()
            self._emit(self.order.release())
            if not self.worker.wait(self.settings.correction_wait_s, tick=lambda: self._poll(cameras=False)):
                log.warning("waypoint %d: the pipeline did not catch up within %.0f s; correcting from an older "
                            "estimate", self._waypoint, self.settings.correction_wait_s)
            log.info("waypoint %d: waited %.1f s for the pipeline", self._waypoint, time.monotonic() - t0)
        est = self.pipeline.latest("fused")
        if est is None or not est.constrained:
            return False
        std_mm = _position_std_mm(est)
        if std_mm > self.settings.min_confidence_mm:
            log.info("waypoint %d: fused estimate not confident (%.1f mm); goal kept", self._waypoint, std_mm)
            return False
        new_goal = (est.world_T_obj @ np.r_[self.contact_point_obj, 1.0])[:3]
        move_m, too_far = late_replan_move(self.goal, new_goal)
        if self._waypoint > self.settings.late_after and too_far:
            log.warning("waypoint %d: late correction of %.1f mm refused (over %.0f mm: the estimate turning); "
                        "goal kept", self._waypoint, 1e3 * move_m, 1e3 * LATE_REPLAN_MAX_MOVE_M)
            return False
        log.info("waypoint %d: goal corrected by %s mm", self._waypoint, np.round(1e3 * (new_goal - self.goal), 2))
        self.goal = new_goal
        self.goal_history.append(self.goal.tolist())
        return True

    # --------------------------------------------------------------------------------------- motion
    def _move_to(self, target: np.ndarray, speed_mps: float, *, tolerance_m: float | None = None,
                 cameras: bool = True) -> None:
        self.driver.move_linear(target, speed_mps, self.settings.accel_mps2, asynchronous=True)
        if self.driver.dry_run:
            self._poll(cameras=cameras)  # nothing moves in a dry run: read and estimate once per waypoint
            return
        tol = self.settings.reach_tolerance_m if tolerance_m is None else tolerance_m
        deadline = time.monotonic() + self.settings.waypoint_timeout_s
        while True:
            state = self._poll(cameras=cameras)
            if np.linalg.norm(state.world_T_hand[:3, 3] - target[:3, 3]) < tol:
                return
            if time.monotonic() > deadline:
                raise TimeoutError(f"waypoint {self._waypoint} not reached within {self.settings.waypoint_timeout_s} s")

    def _touch_step(self, xy, z: float) -> None:
        """Move to a touch height and hold there; then read a fresh GelSight frame (and the force)."""
        s = self.settings
        self._move_to(_hand_down([xy[0], xy[1], z]), s.touch_speed_mps, tolerance_m=s.touch_reach_tolerance_m,
                      cameras=False)
        self._gel_check()

    def _touch(self) -> None:
        """Guarded descent in steps until the GelSight sees contact, press to the configured depth, lift."""
        s = self.settings
        if self.sensors is None and not any(r.kind == "gelsight" for r in self.cameras):
            log.warning("touch skipped: no GelSight source")
            return
        here = self.driver.read_state().world_T_hand[:3, 3].copy()
        floor_z = self.rig.safety.table_z_m + self.rig.safety.min_table_clearance_m + 1e-3
        bottom_z = max(here[2] - s.max_touch_travel_mm / 1000.0, floor_z)
        for _ in range(2):   # the background and the noise floor, if not seen yet
            if self._contact is None or self._contact.image_threshold is None:
                self._gel_check()
        z, steps = here[2], 0
        while not self.touched:
            if z <= bottom_z + 1e-9:
                log.warning("touch: no contact within %.1f mm of descent", 1e3 * (here[2] - z))
                break
            if self.driver.dry_run and steps >= 3:
                break
            z = max(z - s.touch_step_mm / 1000.0, bottom_z)
            self._touch_step(here, z)
            steps += 1
        if self.touched:
            log.info("touch: contact at hand z %.4f m after %d steps; pressing %.1f mm", z, steps, s.press_depth_mm)
            self._touch_step(here, max(z - s.press_depth_mm / 1000.0, floor_z))
            for _ in range(s.settled_frames - 1):
                self._gel_check()
        # lift off so the last frames show the gel released; the touch is then processed
        self._move_to(_hand_down(here), s.speed_mps, cameras=False)
        self._gel_check()

    # ------------------------------------------------------------------------------------- sensing
    def _emit(self, records) -> None:
        """Records in stamp order: to the log, then, as the log holds them, to the pipeline (its thread,
        or inline)."""
        for record in records:
            self.writer.write(record)
            if isinstance(record, CameraFrame):
                record = as_logged(record, getattr(self.writer, "color_encoding", "raw"),
                                   getattr(self.writer, "jpeg_quality", 95))
            if self.worker is not None:
                self.worker.put(record)
            else:
                self.pipeline.consume(record)

    def _gel_check(self) -> None:
        """A GelSight frame newer than now (sim: rendered at this poll; real: the next one to arrive)."""
        if self.sensors is not None:
            self._poll(cameras=False, gelsight=True)
            return
        seen = self._gel_stamp
        deadline = time.monotonic() + self.settings.gel_wait_s
        while True:
            self._poll(cameras=False)
            if self._gel_stamp > seen or time.monotonic() > deadline:
                break
        if self._gel_stamp <= seen:
            log.warning("touch: no fresh GelSight frame within %.1f s", self.settings.gel_wait_s)
        if self._contact is not None and self._contact.image_threshold is not None and \
                self._contact.in_contact(force_n=self.driver.tcp_force()):
            self.touched = True

    def _poll(self, cameras: bool = True, gelsight: bool = False):
        """Read the robot state (raising on a lost or stopped robot) and the frames that came; record all.

        ``cameras``/``gelsight`` choose what the sim renders; real frames are always drained."""
        wait = self.settings.poll_period_s - (time.monotonic() - self._last_poll)
        if wait > 0:
            time.sleep(wait)
        self._last_poll = time.monotonic()
        self.polls += 1
        self._heartbeat()
        state = self.driver.read_state()
        self._last_stamp = state.stamp_ns
        self.order.push(state)
        if self.sensors is not None:
            truth = self.driver.read_sim_truth()
            in_contact = False
            if gelsight:
                frame, gel_truth = self.sensors.gelsight(truth, state.stamp_ns)
                in_contact = bool(gel_truth.mask.any())
                self._gelsight(frame)
                self.order.push(gel_truth)
            self.order.push(GroundTruth(state.stamp_ns, self.world.world_T_obj, truth, in_contact))
            if cameras:
                for frame in self.sensors.camera_frames(truth, state.stamp_ns):
                    self.order.push(frame)
        self._drain_readers()
        self._emit(self.order.release())
        self._report(state)
        return state

    def _drain_readers(self) -> None:
        for reader in self.cameras:
            for record in reader.drain():
                if isinstance(record, GelSightFrame):
                    self._gelsight(record)
                else:
                    self.order.push(record)

    def _gelsight(self, frame: GelSightFrame) -> None:
        """Contact when a frame departs from the first (no-contact) frame by more than the noise floor (the
        departure of the second frame) plus a margin: sensor noise alone departs by ~16 dn in the sim."""
        if self._contact is None:
            self._contact = ContactMonitor(frame.image, force_threshold_n=self.rig.safety.contact_force_n)
            self._contact.image_threshold = None
        elif self._contact.image_threshold is None:
            floor = self._contact.image_departure(frame.image)
            self._contact.image_threshold = floor + self.settings.contact_margin_dn
            log.info("GelSight noise floor %.1f dn: contact above %.1f dn", floor, self._contact.image_threshold)
        elif self._contact.in_contact(frame.image):
            self.touched = True
        self._gel_stamp = max(self._gel_stamp, frame.stamp_ns)
        self.order.push(frame)

    def _report(self, state) -> None:
        now = time.monotonic()
        if now - self._last_status < 0.5:
            return
        rate = (self.polls - self._polls_at_status) / (now - self._last_status) if self._last_status else 0.0
        self._last_status, self._polls_at_status = now, self.polls
        est = self.pipeline.latest("fused")
        conf = "unseen"
        if est is not None and est.constrained:
            conf = f"±{_position_std_mm(est):.1f} mm"
        backlog = "" if self.worker is None else f" | queue {self.worker.backlog}"
        self.status(f"waypoint {self._waypoint:3d}/{self.settings.waypoints} | hand z {state.world_T_hand[2, 3]:.3f} m"
                    f" | object {conf} | touch {'yes' if self.touched else 'no'} | loop {rate:.1f} Hz{backlog}")
