"""``vtloc run``: the online session on a UR robot (or the controller simulator), recorded to MCAP.

``--cameras sim`` renders the simulated scene at the simulator's true pose. ``--cameras usb`` and
``--cameras realsense`` read the rig's cameras live: each rig camera (and the GelSight) names its source
in its ``device`` field (an OpenCV index, a device path, a video file, or ``realsense``), and
``usb:NAME=DEVICE,...`` overrides or adds sources by rig camera name (``gelsight`` for the GelSight).
With ``realsense``, a rig camera with depth and no device is the RealSense. The session itself is
``vtloc.fusion.session.online.run_online``; its settings are ``configs/session/online.yaml``, recorded in
the log so that ``vtloc replay`` reproduces the run.
"""

from __future__ import annotations

import argparse
import sys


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
    parser.add_argument("--foxglove", nargs="?", const="127.0.0.1:8765", default=None, metavar="HOST:PORT",
                        help="also stream the session live to Foxglove through a WebSocket server (default "
                             "127.0.0.1:8765, loopback only unless a host is named); the log is the same")


def _status(line: str) -> None:
    sys.stderr.write("\r" + line[:110].ljust(110))
    sys.stderr.flush()


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from vtloc.frontends.core.errors import ConfigError
    from vtloc.frontends.core.rig import load_rig
    from vtloc.frontends.objects.library import load_object
    from vtloc.fusion.eval.report import write_json
    from vtloc.fusion.session.online import OnlineRequest, run_online

    rig = load_rig(args.rig)
    obj = load_object(args.object)
    goal = None
    if args.goal:
        goal = np.array([float(v) for v in args.goal.split(",")], dtype=np.float64)
        if goal.shape != (3,):
            raise ConfigError(f"--goal {args.goal!r}: expected X,Y,Z")
    world = sensors = None
    try:
        if args.cameras == "sim":
            from vtloc.sim.world.online_sensors import OnlineSensors
            from vtloc.sim.world.scenario import load_scenario
            from vtloc.sim.world.world import SimWorld

            world = SimWorld(load_scenario(args.scenario), rig, obj, seed=args.seed)
            rig = world.rig   # the simulated cell's rig, with the calibration uncertainty its scenario claims
            sensors = OnlineSensors(world)
            if goal is None:
                goal = world.initial_goal
        elif goal is None:
            raise ConfigError("--goal X,Y,Z is required with real cameras")
        if args.foxglove is not None:
            from vtloc.fusion.session.live import parse_address

            host, port = parse_address(args.foxglove)
            print(f"streaming the session to Foxglove: open ws://{host}:{port}", file=sys.stderr)
        request = OnlineRequest(args.robot, args.out, tuple(float(v) for v in goal), cameras=args.cameras,
                                dry_run=args.dry_run, waypoints=args.waypoints,
                                approach_height_m=args.approach_height, speed_mps=args.speed,
                                foxglove=args.foxglove)
        try:
            report = run_online(request, rig, obj, sensors=sensors, world=world,
                                sim_metadata=world.metadata() if world is not None else None, status=_status)
        finally:
            sys.stderr.write("\n")
    finally:
        if world is not None:
            world.close()
    result, summary = report.result, report.summary()
    touch = "made" if result.touched else "not made"
    print(f"online session finished: {result.waypoints_done} waypoints, touch {touch}, "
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
