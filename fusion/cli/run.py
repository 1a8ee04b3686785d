"""``vtloc run``: the online session on a UR robot (or the controller simulator), recorded to MCAP.

``--cameras sim`` renders the simulated scene at the simulator's true pose. ``--cameras usb`` and
``--cameras realsense`` read the rig's cameras live: each rig camera (and the GelSight) names its source
in its ``device`` field (an OpenCV index, a device path, a video file, or ``realsense``), and
``usb:NAME=DEVICE,...`` overrides or adds sources by rig camera name (``gelsight`` for the GelSight).
With ``realsense``, a rig camera with depth and no device is the RealSense.
The log's metadata records the estimator and pipeline settings, so ``vtloc replay`` reproduces the run.
"""

from __future__ import annotations

import argparse
import logging
import sys

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", required=True, metavar="HOST",
                        help="the robot controller's address (the simulator: a 127.0.0.x address)")
    parser.add_argument("--rig", default="ur5e_collocated", help="rig config name or YAML path")
    parser.add_argument("--object", default="box_cutter", metavar="NAME|PATH", help="object name or mesh path")
    parser.add_argument("--cameras", default="sim", metavar="SOURCE",
                        help="'sim' (render the simulated scene at the simulator's true pose), or 'usb' / "
                             "'realsense' (the rig's camera devices), optionally with overrides "
                             "'usb:rgbd=0,wide=/dev/video2,gelsight=4' (index, device path or video file; "
                             "'realsense' for a D400)")
    parser.add_argument("--scenario", default="paper", help="sim scenario (object placement, goal error, noise)")
    parser.add_argument("--goal", metavar="X,Y,Z", help="initial goal in world metres (required for real cameras)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulated scene")
    parser.add_argument("--waypoints", type=int, default=100, help="waypoints of the approach")
    parser.add_argument("--approach-height", type=float, default=0.6, metavar="M",
                        help="start this far above the goal (m)")
    parser.add_argument("--speed", type=float, default=0.1, metavar="M/S", help="approach speed (m/s)")
    parser.add_argument("--dry-run", action="store_true", help="read and estimate, never command the arm")
    parser.add_argument("--out", required=True, metavar="LOG.mcap", help="the log to record")
    parser.add_argument("--json", metavar="PATH", help="write the final estimate as JSON ('-' for stdout)")


def _device(text: str) -> int | str:
    return int(text) if text.isdigit() else text


def camera_devices(spec: str, rig) -> list[tuple[str, str, str]]:
    """(name, kind, device) of each live source of ``--cameras usb[:NAME=DEV,...]`` or ``realsense[:...]``
    (see the module doc), checked against the rig before anything is opened."""
    from vtloc.frontends.core.errors import ConfigError

    kind, _, rest = spec.partition(":")
    if kind not in ("usb", "realsense"):
        raise ConfigError(f"--cameras {spec!r}: expected sim, usb[:NAME=DEVICE,...] or realsense[:NAME=DEVICE,...]")
    overrides = {}
    for item in filter(None, (p.strip() for p in rest.split(","))):
        name, eq, dev = item.partition("=")
        if not eq or not dev:
            raise ConfigError(f"--cameras {spec!r}: {item!r} is not NAME=DEVICE")
        overrides[name.strip()] = dev.strip()
    names = [c.name for c in rig.cameras] + ["gelsight"]
    unknown = sorted(set(overrides) - set(names))
    if unknown:
        raise ConfigError(f"--cameras {spec!r}: no {unknown} in rig {rig.name!r} (it has {names})")
    out = []
    for cam in rig.cameras:
        dev = overrides.get(cam.name) or cam.device or ("realsense" if kind == "realsense" and cam.has_depth else None)
        if dev is None:
            log.warning("camera %s has no device (rig field device or --cameras %s:%s=...): not read",
                        cam.name, kind, cam.name)
        else:
            out.append((cam.name, "camera", dev))
    if not out:
        raise ConfigError(f"--cameras {spec!r}: no camera of rig {rig.name!r} has a device")
    gel = overrides.get("gelsight") or rig.gelsight.device
    if gel:
        out.append(("gelsight", "gelsight", gel))
    else:
        log.warning("no GelSight device (rig gelsight.device or --cameras %s:gelsight=...): no touch", kind)
    return out


def open_cameras(spec: str, rig) -> list:
    """A started ``FrameReader`` per live source of ``spec``; each file is read at its own frame rate."""
    from vtloc.fusion.robot.cameras import FrameReader, GelSightMini, RealSenseSource, UsbCamera, UvcSource

    readers = []
    try:
        for name, kind, dev in camera_devices(spec, rig):
            if kind == "gelsight":
                g = rig.gelsight
                source = GelSightMini(UvcSource(_device(dev), width=g.width, height=g.height, realtime=True))
            elif dev == "realsense":
                cam = rig.camera(name)
                source = RealSenseSource(name, cam.width, cam.height, round(cam.rate_hz))
            else:
                cam = rig.camera(name)
                source = UsbCamera(name, UvcSource(_device(dev), width=cam.width, height=cam.height, realtime=True))
            readers.append(FrameReader(name, source, kind=kind))
    except BaseException:
        for r in readers:
            r.close()
        raise
    return readers


def _status(line: str) -> None:
    sys.stderr.write("\r" + line[:110].ljust(110))
    sys.stderr.flush()


# After an error (a lost connection, Ctrl-C, a protective stop) the process ends at most this long after
# the stop starts, even if a client call blocks (see safety.StopGuard).
EXIT_DEADLINE_S = 2.0


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import json

    import numpy as np

    from vtloc.frontends.core.errors import ConfigError
    from vtloc.frontends.core.rig import load_rig
    from vtloc.fusion.estimator.config import load_estimator_config
    from vtloc.fusion.eval.report import write_json
    from vtloc.fusion.log.writer import LogWriter, object_metadata
    from vtloc.fusion.pipeline.pipeline import Pipeline
    from vtloc.fusion.robot.driver import RobotDriver
    from vtloc.fusion.session.fused import DEMO_SETTINGS
    from vtloc.fusion.session.robot import OnlineSession, OnlineSettings
    from vtloc.fusion.session.servo import final_replans
    from vtloc.sim.objects.library import load_object

    rig = load_rig(args.rig)
    obj = load_object(args.object)
    settings = OnlineSettings(approach_height_m=args.approach_height, waypoints=args.waypoints,
                              speed_mps=args.speed,
                              corrections_at=tuple(k for k in (int(0.4 * args.waypoints), int(0.8 * args.waypoints),
                                                                *final_replans(args.waypoints))
                                                   if 0 < k < args.waypoints),
                              late_after=int(0.8 * args.waypoints),
                              exit_deadline_s=EXIT_DEADLINE_S)
    world = sensors = None
    readers: list = []
    if args.goal:
        goal = np.array([float(v) for v in args.goal.split(",")], dtype=np.float64)
        if goal.shape != (3,):
            raise ConfigError(f"--goal {args.goal!r}: expected X,Y,Z")
    if args.cameras == "sim":
        from vtloc.sim.world.online_sensors import OnlineSensors
        from vtloc.sim.world.scenario import load_scenario
        from vtloc.sim.world.world import SimWorld

        world = SimWorld(load_scenario(args.scenario), rig, obj, seed=args.seed)
        sensors = OnlineSensors(world)
        if not args.goal:
            goal = world.initial_goal
    else:
        if not args.goal:
            raise ConfigError("--goal X,Y,Z is required with real cameras")
        camera_devices(args.cameras, rig)   # a bad spec fails here, before the robot is touched
    # The sequential mode (a comparison) runs the paper's aligner on its two coarsest levels, as the demo
    # does: the full pyramid takes minutes per touch on a small machine.
    est_cfg = load_estimator_config()
    pipeline = Pipeline(rig, obj, est_cfg, settings=DEMO_SETTINGS)
    metadata = {"session": {"kind": "robot", "host": args.robot, "cameras": args.cameras,
                            "dry_run": str(args.dry_run)},
                "object": object_metadata(obj.config.name, getattr(obj, "source_path", None)),
                "vtloc_session": {"estimator_config": json.dumps(dataclasses.asdict(est_cfg)),
                                  "pipeline_settings": json.dumps(dataclasses.asdict(pipeline.settings))}}
    if world is not None:
        metadata.update(world.metadata())
    driver = None
    try:
        driver = RobotDriver(args.robot, rig.safety, dry_run=args.dry_run, sim_truth=args.cameras == "sim")
        if args.cameras != "sim":
            readers = open_cameras(args.cameras, rig)   # opened last: frames start with the session
        writer = LogWriter(args.out, rig=rig, metadata=metadata)
        session = OnlineSession(driver, writer, pipeline, rig, goal, obj.config.contact_point_m, sensors=sensors,
                                world=world, cameras=readers, settings=settings, status=_status)
        result = session.run()
    finally:
        sys.stderr.write("\n")
        if driver is not None:
            driver.close()
        for reader in readers:
            reader.close()
        if world is not None:
            world.close()
    fused = result.estimates.get("fused")
    summary = {"log": args.out, "waypoints_done": result.waypoints_done, "touched": result.touched,
               "goal_history": result.goal_history, "loop": result.loop, "diagnostics": pipeline.diagnostics(),
               "world_T_obj": fused.world_T_obj.tolist(), "cov": fused.cov.tolist(), "constrained": fused.constrained}
    if result.truth_world_T_obj is not None:
        from vtloc.frontends.core.poses import pose_error

        dt, da = pose_error(result.truth_world_T_obj, fused.world_T_obj)
        summary["error"] = {"trans_mm": 1e3 * dt, "rot_deg": float(np.degrees(da))}
    print(f"online session finished: {result.waypoints_done} waypoints, touch {'made' if result.touched else 'not made'}, "
          f"log {args.out}")
    loop = result.loop
    print(f"control loop (approach and touch): {loop['polls']} polls in {loop['wall_s']:.1f} s "
          f"({loop['loop_hz'] or 0.0:.1f} Hz); pipeline backlog at most {loop['max_backlog']} records")
    if "error" in summary:
        print(f"fused error against the simulator's truth: {summary['error']['trans_mm']:.2f} mm, "
              f"{summary['error']['rot_deg']:.2f} deg")
    if args.json:
        write_json(args.json, summary)
    return 0
