"""``vtloc run``: the online session on a UR robot (or the controller simulator), recorded to MCAP."""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", required=True, metavar="HOST",
                        help="the robot controller's address (the simulator: a 127.0.0.x address)")
    parser.add_argument("--rig", default="ur5e_collocated", help="rig config name or YAML path")
    parser.add_argument("--object", default="box_cutter", metavar="NAME|PATH", help="object name or mesh path")
    parser.add_argument("--cameras", default="sim", metavar="SOURCE",
                        help="'sim' (render the simulated scene at the simulator's true pose), "
                             "'usb:RGBD,WIDE[,GEL]' (OpenCV device indices or paths), or 'realsense:WIDE[,GEL]'")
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


def _status(line: str) -> None:
    sys.stderr.write("\r" + line[:110].ljust(110))
    sys.stderr.flush()


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from vtloc.frontends.errors import ConfigError
    from vtloc.frontends.rig import load_rig
    from vtloc.sim.object_library import load_object

    from .estimator_config import load_estimator_config
    from .mcap_writer import LogWriter
    from .pipeline import Pipeline, PipelineSettings
    from .report_io import write_json
    from .robot_driver import RobotDriver
    from .session_robot import OnlineSession, OnlineSettings

    rig = load_rig(args.rig)
    obj = load_object(args.object)
    settings = OnlineSettings(approach_height_m=args.approach_height, waypoints=args.waypoints,
                              speed_mps=args.speed,
                              corrections_at=tuple(k for k in (int(0.4 * args.waypoints), int(0.8 * args.waypoints))
                                                   if 0 < k < args.waypoints))
    world = sensors = None
    if args.cameras == "sim":
        from vtloc.sim.online_sensors import OnlineSensors
        from vtloc.sim.scenario import load_scenario
        from vtloc.sim.world import SimWorld

        world = SimWorld(load_scenario(args.scenario), rig, obj, seed=args.seed)
        sensors = OnlineSensors(world)
        goal = world.initial_goal
    else:
        if not args.goal:
            raise ConfigError("--goal X,Y,Z is required with real cameras")
        raise ConfigError(f"--cameras {args.cameras!r}: real camera sessions are not wired into `vtloc run` yet "
                          "(the drivers exist in vtloc.fusion.camera_drivers); use --cameras sim")
    if args.goal:
        goal = np.array([float(v) for v in args.goal.split(",")], dtype=np.float64)
        if goal.shape != (3,):
            raise ConfigError(f"--goal {args.goal!r}: expected X,Y,Z")
    pipeline = Pipeline(rig, obj, load_estimator_config(), settings=PipelineSettings())
    metadata = {"session": {"kind": "robot", "host": args.robot, "cameras": args.cameras,
                            "dry_run": str(args.dry_run)}}
    driver = RobotDriver(args.robot, rig.safety, dry_run=args.dry_run, sim_truth=args.cameras == "sim")
    try:
        writer = LogWriter(args.out, rig=rig, metadata=metadata)
        session = OnlineSession(driver, writer, pipeline, rig, goal, obj.config.contact_point_m, sensors=sensors,
                                world=world, settings=settings, status=_status)
        result = session.run()
    finally:
        sys.stderr.write("\n")
        driver.close()
        if world is not None:
            world.close()
    fused = result.estimates.get("fused")
    summary = {"log": args.out, "waypoints_done": result.waypoints_done, "touched": result.touched,
               "goal_history": result.goal_history,
               "world_T_obj": fused.world_T_obj.tolist(), "cov": fused.cov.tolist(), "constrained": fused.constrained}
    if result.truth_world_T_obj is not None:
        from vtloc.frontends.poses import pose_error

        dt, da = pose_error(result.truth_world_T_obj, fused.world_T_obj)
        summary["error"] = {"trans_mm": 1e3 * dt, "rot_deg": float(np.degrees(da))}
    print(f"online session finished: {result.waypoints_done} waypoints, touch {'made' if result.touched else 'not made'}, "
          f"log {args.out}")
    if "error" in summary:
        print(f"fused error against the simulator's truth: {summary['error']['trans_mm']:.2f} mm, "
              f"{summary['error']['rot_deg']:.2f} deg")
    if args.json:
        write_json(args.json, summary)
    return 0
