"""``vtloc run --calibration-poses N``: plan and record a hand-eye calibration session on the robot.

The hand moves to N planned poses viewing the calibration board (``frontends.core.calibration_poses``) and
holds still at each while the cameras record; the log is what ``vtloc calibrate-hand-eye`` and
``vtloc calibrate-latency`` read. Every pose is checked against the workspace box and the table clearance
(``robot.safety.check_target``) before the first motion is sent, so a plan that leaves the box is refused
whole; the driver checks each command again. The dry run reads and records at every pose but sends
nothing. Every way out stops the arm first, then flushes the log (``robot.safety.StopGuard``).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vtloc.frontends.core.calibration_poses import ViewPlan, plan_board_views
from vtloc.frontends.core.charuco import BoardSpec
from vtloc.frontends.core.errors import SafetyError
from vtloc.frontends.core.poses import rotation_angle
from vtloc.frontends.core.records import GroundTruth
from vtloc.frontends.core.rig import RigConfig
from vtloc.fusion.estimator.state_buffer import StampOrder
from vtloc.fusion.log.writer import LogWriter
from vtloc.fusion.robot.driver import RobotDriver
from vtloc.fusion.robot.safety import StopGuard, check_motion, check_target
from vtloc.fusion.robot.sources import camera_devices, open_cameras

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CalibrationRunSettings:
    poses: int = 20
    hold_s: float = 1.0                # at each pose, while the cameras record
    speed_mps: float = 0.05
    accel_mps2: float = 0.3
    reach_tolerance_m: float = 5e-4
    reach_tolerance_deg: float = 0.1
    pose_timeout_s: float = 30.0
    poll_period_s: float = 0.008
    holdback_s: float = 0.2
    seed: int = 0
    plan: ViewPlan = field(default_factory=ViewPlan)
    exit_deadline_s: float | None = None


@dataclass
class CalibrationRunResult:
    log_path: str
    poses: list[np.ndarray]
    poses_done: int
    dry_run: bool
    polls: int


def plan_calibration_poses(rig: RigConfig, world_T_board: np.ndarray, spec: BoardSpec,
                           settings: CalibrationRunSettings) -> list[np.ndarray]:
    """The session's poses, every one checked against the workspace box and the table before any is sent;
    a SafetyError names the first that is not allowed."""
    plan = dataclasses.replace(settings.plan, count=settings.poses)
    poses = plan_board_views(world_T_board, spec.size_m, spec.corners_m(), rig, plan, seed=settings.seed)
    for i, T in enumerate(poses):
        try:
            check_target(T, rig.safety)
        except SafetyError as exc:
            raise SafetyError(f"calibration pose {i + 1} of {len(poses)}: {exc}; no motion was sent") from None
    check_motion(settings.speed_mps, settings.accel_mps2, rig.safety)
    return poses


class CalibrationSession:
    """Moves through the poses and records everything in stamp order (the log is all it produces)."""

    def __init__(self, driver: RobotDriver, writer, poses: list[np.ndarray], settings: CalibrationRunSettings,
                 *, sensors=None, world=None, cameras=(), status: Callable[[str], None] | None = None):
        self.driver, self.writer, self.poses, self.settings = driver, writer, poses, settings
        self.sensors, self.world, self.cameras = sensors, world, list(cameras)
        self.status = status or (lambda line: None)
        self.order = StampOrder(int(settings.holdback_s * 1e9))
        self.polls = 0
        self._last_poll = 0.0
        self._pose = 0

    def run(self) -> CalibrationRunResult:
        done = 0
        with StopGuard(self.driver.stop, self._flush, exit_deadline_s=self.settings.exit_deadline_s):
            for i, T in enumerate(self.poses):
                self._pose = i + 1
                self._move_to(T)
                self._hold(self.settings.hold_s)
                done = i + 1
            for reader in self.cameras:
                reader.stop()
            self._drain()
        return CalibrationRunResult(str(getattr(self.writer, "path", "")), self.poses, done, self.driver.dry_run,
                                    self.polls)

    def _flush(self) -> None:
        try:
            for record in self.order.flush():
                self.writer.write(record)
        finally:
            self.writer.close()

    def _move_to(self, target: np.ndarray) -> None:
        s = self.settings
        self.driver.move_linear(target, s.speed_mps, s.accel_mps2, asynchronous=True)
        if self.driver.dry_run:
            self._poll()     # nothing moves: read and record once at each pose
            return
        deadline = time.monotonic() + s.pose_timeout_s
        while True:
            state = self._poll()
            T = state.world_T_hand
            if (np.linalg.norm(T[:3, 3] - target[:3, 3]) < s.reach_tolerance_m
                    and np.degrees(rotation_angle(T[:3, :3].T @ target[:3, :3])) < s.reach_tolerance_deg):
                return
            if time.monotonic() > deadline:
                raise TimeoutError(f"calibration pose {self._pose} not reached within {s.pose_timeout_s} s")

    def _hold(self, seconds: float) -> None:
        if self.driver.dry_run:
            return
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self._poll()

    def _poll(self):
        wait = self.settings.poll_period_s - (time.monotonic() - self._last_poll)
        if wait > 0:
            time.sleep(wait)
        self._last_poll = time.monotonic()
        self.polls += 1
        state = self.driver.read_state()
        self.order.push(state)
        if self.sensors is not None:
            truth = self.driver.read_sim_truth()
            self.order.push(GroundTruth(state.stamp_ns, self.world.world_T_obj, truth, False))
            for frame in self.sensors.camera_frames(truth, state.stamp_ns):
                self.order.push(frame)
        self._drain()
        for record in self.order.release():
            self.writer.write(record)
        self.status(f"calibration pose {self._pose}/{len(self.poses)} | hand {np.round(state.world_T_hand[:3, 3], 3)}")
        return state

    def _drain(self) -> None:
        for reader in self.cameras:
            for record in reader.drain():
                self.order.push(record)


def run_calibration_session(robot_host: str, out: str, rig: RigConfig, world_T_board: np.ndarray, spec: BoardSpec,
                            settings: CalibrationRunSettings, *, cameras: str = "sim", dry_run: bool = False,
                            sensors=None, world=None, metadata: dict | None = None,
                            status: Callable[[str], None] | None = None) -> CalibrationRunResult:
    """Plan (and check) the poses, then record the session; the arm is stopped and the log flushed on every
    way out."""
    poses = plan_calibration_poses(rig, world_T_board, spec, settings)
    if cameras != "sim":
        camera_devices(cameras, rig)   # a bad spec fails here, before the robot is touched
    meta = {"session": {"kind": "calibration", "host": robot_host, "cameras": cameras, "dry_run": str(dry_run),
                        "board": str(spec), "poses": str(len(poses))}}
    meta.update(metadata or {})
    driver, readers = None, []
    try:
        driver = RobotDriver(robot_host, rig.safety, dry_run=dry_run, sim_truth=cameras == "sim")
        if cameras != "sim":
            readers = open_cameras(cameras, rig)
        writer = LogWriter(out, rig=rig, metadata=meta)
        session = CalibrationSession(driver, writer, poses, settings, sensors=sensors, world=world, cameras=readers,
                                     status=status)
        return session.run()
    finally:
        if driver is not None:
            driver.close()
        for reader in readers:
            reader.close()
