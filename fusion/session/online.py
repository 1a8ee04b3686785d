"""``run_online``: one online session wired up, from a request to a report.

It builds the pipeline with the ``online`` session profile (``configs/session/online.yaml``), the robot
driver, the log (whose metadata records the estimator and pipeline settings, so ``vtloc replay``
reproduces the run) and the ``OnlineSession`` (``session.robot``), runs it, and closes everything on every
way out. The sensors are real cameras (``request.cameras``: a ``usb`` or ``realsense`` spec, see
``robot.sources``) or, with ``cameras="sim"``, the simulated ones the caller passes in (``sensors`` and
their ``world``): this module never imports the simulator. With ``request.foxglove`` the session is also
streamed live to Foxglove (``session.live``); the log is the same either way.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vtloc.frontends.core.errors import ConfigError
from vtloc.frontends.core.poses import pose_distance_m_rad
from vtloc.frontends.core.rig import RigConfig
from vtloc.frontends.objects.library import ObjectModel
from vtloc.fusion.log.writer import LogWriter, object_metadata
from vtloc.fusion.pipeline.pipeline import Pipeline
from vtloc.fusion.robot.driver import RobotDriver
from vtloc.fusion.robot.sources import camera_devices, open_cameras
from vtloc.fusion.session.profile import load_session_profile
from vtloc.fusion.session.robot import OnlineResult, OnlineSession, OnlineSettings
from vtloc.fusion.session.servo import final_replans

# After an error (a lost connection, Ctrl-C, a protective stop) the process ends at most this long after
# the stop starts, even if a client call blocks (see safety.StopGuard): stopL is waited for 1 s at most,
# the disconnects 0.5 s, and the log is finished in between.
EXIT_DEADLINE_S = 2.5


@dataclass(frozen=True)
class OnlineRequest:
    """What ``vtloc run`` asks for."""

    robot_host: str
    out: str
    goal_world_xyz: tuple[float, float, float]
    cameras: str = "sim"               # "sim", or a usb/realsense spec (robot.sources)
    dry_run: bool = False
    waypoints: int = 100
    approach_height_m: float = 0.6
    speed_mps: float = 0.1
    profile: str = "online"
    foxglove: str | None = None        # HOST:PORT to stream the session to Foxglove (session.live); None: off


@dataclass
class OnlineReport:
    result: OnlineResult
    diagnostics: dict

    def summary(self) -> dict:
        """The ``--json`` content: the final fused estimate, the loop figures, and the error against the
        simulator's truth when there is one."""
        r = self.result
        fused = r.estimates.get("fused")
        out = {"log": r.log_path, "waypoints_done": r.waypoints_done, "touched": r.touched,
               "goal_history": r.goal_history, "loop": r.loop, "diagnostics": self.diagnostics,
               "world_T_obj": fused.world_T_obj.tolist(), "cov": fused.cov.tolist(), "constrained": fused.constrained}
        if r.truth_world_T_obj is not None:
            dt, da = pose_distance_m_rad(r.truth_world_T_obj, fused.world_T_obj)
            out["error"] = {"trans_mm": 1e3 * dt, "rot_deg": float(np.degrees(da))}
        return out


def online_settings(request: OnlineRequest) -> OnlineSettings:
    """The approach: the paper's corrections at 40 % and 80 %, vtloc's late ones, refinements after 80 %."""
    n = request.waypoints
    return OnlineSettings(approach_height_m=request.approach_height_m, waypoints=n, speed_mps=request.speed_mps,
                          corrections_at=tuple(k for k in (int(0.4 * n), int(0.8 * n), *final_replans(n)) if 0 < k < n),
                          late_after=int(0.8 * n), exit_deadline_s=EXIT_DEADLINE_S)


def run_online(request: OnlineRequest, rig: RigConfig, obj: ObjectModel, *, sensors=None, world=None,
               sim_metadata: dict | None = None, status: Callable[[str], None] | None = None,
               on_stuck: Callable[[BaseException], None] | None = None, force: bool = True) -> OnlineReport:
    """Run one online session; the arm is stopped and the log flushed on every way out.

    ``on_stuck(cause)`` ends the process when the way out itself blocks (see ``safety.StopGuard``);
    ``force=False`` refuses an existing log file."""
    if request.cameras == "sim":
        if sensors is None:
            raise ConfigError("--cameras sim needs the simulated sensors")
    else:
        camera_devices(request.cameras, rig)   # a bad spec fails here, before the robot is touched
    profile = load_session_profile(request.profile)
    est_cfg = profile.estimator_config()
    pipeline = Pipeline(rig, obj, est_cfg, settings=profile.pipeline)
    metadata = {"session": {"kind": "robot", "host": request.robot_host, "cameras": request.cameras,
                            "dry_run": str(request.dry_run)},
                "object": object_metadata(obj.config.name, getattr(obj, "source_path", None)),
                "vtloc_session": {"estimator_config": json.dumps(dataclasses.asdict(est_cfg)),
                                  "pipeline_settings": json.dumps(dataclasses.asdict(pipeline.settings))}}
    metadata.update(sim_metadata or {})
    driver = None
    readers: list = []
    try:
        driver = RobotDriver(request.robot_host, rig.safety, dry_run=request.dry_run,
                             sim_truth=request.cameras == "sim")
        if request.cameras != "sim":
            readers = open_cameras(request.cameras, rig)   # opened last: frames start with the session
        stream = None
        if request.foxglove is not None:     # started before the log, so a port in use fails first
            from vtloc.fusion.session.live import LiveStream, LiveWriter

            stream = LiveStream(request.foxglove, rig, pipeline, obj.visual_mesh)
        try:
            writer = LogWriter(request.out, rig=rig, metadata=metadata, overwrite=force,
                               inputs=(getattr(obj, "source_path", None),))
        except BaseException:
            if stream is not None:
                stream.close(linger_s=0.0)
            raise
        if stream is not None:
            writer = LiveWriter(writer, stream)
        session = OnlineSession(driver, writer, pipeline, rig, np.asarray(request.goal_world_xyz, dtype=np.float64),
                                obj.config.contact_point_m, sensors=sensors, world=world, cameras=readers,
                                settings=online_settings(request), status=status, on_stuck=on_stuck)
        result = session.run()
    finally:
        if driver is not None:
            driver.close()
        for reader in readers:
            reader.close()
    return OnlineReport(result, pipeline.diagnostics())
