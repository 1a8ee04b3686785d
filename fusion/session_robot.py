"""The online session: drive the arm through ur-rtde, read the sensors, estimate, servo, record (DESIGN §8.1).

``OnlineSession.run()`` moves to the approach start above the goal, descends along a planned path of
waypoints (``moveL`` per waypoint, checked by the safety limits before sending), corrects the goal at the
correction waypoints from the fused object estimate, then touches: a slow descent that stops when the
GelSight departs from its background and the press depth is reached. Every record goes to the MCAP log
and to the estimation pipeline. Every way out (an exception, Ctrl-C, SIGTERM, a lost or stale connection,
a protective stop) stops the arm first, then flushes the log.

With ``cameras="sim"`` the sensors are rendered from a ``SimWorld`` at the true hand pose that the
controller simulator publishes; otherwise real camera sources are given by the caller.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vtloc.frontends.records import GelSightFrame, GroundTruth
from vtloc.frontends.rig import RigConfig

from .robot_driver import RobotDriver
from .safety import ContactMonitor, StopGuard

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class OnlineSettings:
    approach_height_m: float = 0.6     # start this far above the goal
    waypoints: int = 100
    corrections_at: tuple[int, ...] = (40, 80)
    speed_mps: float = 0.1
    accel_mps2: float = 0.5
    standoff_mm: float = 4.0           # the last waypoint stops this far above the expected contact
    touch_speed_mps: float = 0.004
    press_depth_mm: float = 1.0
    max_touch_travel_mm: float = 25.0
    reach_tolerance_m: float = 5e-4
    waypoint_timeout_s: float = 20.0
    min_confidence_mm: float = 5.0     # replan from the fused estimate only when its position std is below


@dataclass
class OnlineResult:
    estimates: dict
    log_path: str
    waypoints_done: int
    touched: bool
    goal_history: list[list[float]] = field(default_factory=list)
    truth_world_T_obj: np.ndarray | None = None


def _position_std_mm(estimate) -> float:
    """The largest 1σ of the estimate's translation (mm): how far the object may still be off."""
    return 1e3 * float(np.sqrt(np.max(np.linalg.eigvalsh(estimate.cov[3:, 3:]))))


def _hand_down(position) -> np.ndarray:
    from vtloc.sim.motion import hand_pose

    return hand_pose(np.asarray(position, dtype=np.float64))


class OnlineSession:
    def __init__(self, driver: RobotDriver, writer, pipeline, rig: RigConfig, goal_world_xyz, contact_point_obj,
                 *, sensors=None, world=None, settings: OnlineSettings = OnlineSettings(),
                 status: Callable[[str], None] | None = None):
        self.driver = driver
        self.writer = writer
        self.pipeline = pipeline
        self.rig = rig
        self.goal = np.asarray(goal_world_xyz, dtype=np.float64)
        self.contact_point_obj = np.asarray(contact_point_obj, dtype=np.float64)
        self.sensors = sensors           # OnlineSensors (sim) or None
        self.world = world               # the SimWorld behind the sensors, for ground truth
        self.settings = settings
        self.status = status or (lambda line: None)
        self._last_status = 0.0
        self._last_stamp = 0
        self._waypoint = 0
        self._contact: ContactMonitor | None = None
        self.touched = False
        self.goal_history = [self.goal.tolist()]

    # ----------------------------------------------------------------------------------------- running
    def run(self) -> OnlineResult:
        with StopGuard(self.driver.stop, self.writer.close):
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
            estimates = self.pipeline.finish()
            fused = estimates.get("fused") or next(iter(estimates.values()))
            self.writer.write_estimate(self._last_stamp, fused.world_T_obj, fused.cov,
                                       {"final": True, "mode": fused.mode, "constrained": fused.constrained})
        truth = None if self.world is None else self.world.world_T_obj
        return OnlineResult(estimates, str(getattr(self.writer, "path", "")), self._waypoint, self.touched,
                            self.goal_history, truth)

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
        """Aim at the contact point of the fused estimate when it is confident enough; True if moved."""
        est = self.pipeline.steps[-1].estimates.get("fused") if self.pipeline.steps else None
        if est is None or not est.constrained:
            return False
        std_mm = _position_std_mm(est)
        if std_mm > self.settings.min_confidence_mm:
            log.info("waypoint %d: fused estimate not confident (%.1f mm); goal kept", self._waypoint, std_mm)
            return False
        new_goal = (est.world_T_obj @ np.r_[self.contact_point_obj, 1.0])[:3]
        log.info("waypoint %d: goal corrected by %s mm", self._waypoint, np.round(1e3 * (new_goal - self.goal), 2))
        self.goal = new_goal
        self.goal_history.append(self.goal.tolist())
        return True

    # --------------------------------------------------------------------------------------- motion
    def _move_to(self, target: np.ndarray, speed_mps: float) -> None:
        self.driver.move_linear(target, speed_mps, self.settings.accel_mps2, asynchronous=True)
        if self.driver.dry_run:
            self._poll()  # nothing moves in a dry run: read and estimate once per waypoint
            return
        deadline = time.monotonic() + self.settings.waypoint_timeout_s
        while True:
            state = self._poll()
            if np.linalg.norm(state.world_T_hand[:3, 3] - target[:3, 3]) < self.settings.reach_tolerance_m:
                return
            if time.monotonic() > deadline:
                raise TimeoutError(f"waypoint {self._waypoint} not reached within {self.settings.waypoint_timeout_s} s")

    def _touch(self) -> None:
        """Descend slowly until the GelSight sees contact, press to the configured depth, stop."""
        s = self.settings
        here = self.driver.read_state().world_T_hand[:3, 3]
        floor_z = self.rig.safety.table_z_m + self.rig.safety.min_table_clearance_m + 1e-3
        bottom = here.copy()
        bottom[2] = max(here[2] - s.max_touch_travel_mm / 1000.0, floor_z)
        self.driver.move_linear(_hand_down(bottom), s.touch_speed_mps, s.accel_mps2, asynchronous=True)
        contact_z = None
        steps = 0
        while True:
            state = self._poll(gelsight=True)
            steps += 1
            z = state.world_T_hand[2, 3]
            if contact_z is None and self.touched:
                contact_z = z
            if contact_z is not None and z <= contact_z - s.press_depth_mm / 1000.0:
                break
            if self.driver.dry_run and steps > 3:
                break
            if z <= bottom[2] + s.reach_tolerance_m:
                log.warning("touch: no contact within %.0f mm of descent", s.max_touch_travel_mm)
                break
        self.driver.stop()
        for _ in range(3):  # a few settled frames at full press
            self._poll(gelsight=True)
        # lift off so the last frames show the gel released; the touch is then processed
        self.driver.move_linear(_hand_down(here), s.speed_mps, s.accel_mps2, asynchronous=True)
        for _ in range(5):
            self._poll(gelsight=True)

    # ------------------------------------------------------------------------------------- sensing
    def _record(self, record) -> None:
        self.writer.write(record)
        self.pipeline.consume(record)

    def _poll(self, gelsight: bool = False):
        """Read the robot state (raising on a lost or stopped robot), the frames that are due, record all."""
        state = self.driver.read_state()
        self._last_stamp = state.stamp_ns
        self._record(state)
        if self.sensors is not None:
            truth = self.driver.read_sim_truth()
            in_contact = False
            if gelsight and self.sensors.gelsight_due(state.stamp_ns):
                frame, gel_truth = self.sensors.gelsight(truth, state.stamp_ns)
                in_contact = bool(gel_truth.mask.any())
                self._gelsight(frame)
                self.writer.write(gel_truth)
            self.writer.write(GroundTruth(state.stamp_ns, self.world.world_T_obj, truth, in_contact))
            for frame in self.sensors.camera_frames(truth, state.stamp_ns):
                self._record(frame)
        self._report(state)
        return state

    def _gelsight(self, frame: GelSightFrame) -> None:
        if self._contact is None:
            self._contact = ContactMonitor(frame.image)
        elif self._contact.in_contact(frame.image):
            self.touched = True
        self._record(frame)

    def _report(self, state) -> None:
        now = time.monotonic()
        if now - self._last_status < 0.5:
            return
        self._last_status = now
        est = self.pipeline.steps[-1].estimates.get("fused") if self.pipeline.steps else None
        conf = "unseen"
        if est is not None and est.constrained:
            conf = f"±{_position_std_mm(est):.1f} mm"
        self.status(f"waypoint {self._waypoint:3d}/{self.settings.waypoints} | hand z {state.world_T_hand[2, 3]:.3f} m"
                    f" | object {conf} | touch {'yes' if self.touched else 'no'}")
