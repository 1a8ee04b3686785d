"""``vtloc run``: the online session on a UR robot (or the controller simulator), recorded to MCAP.

``--cameras sim`` renders the simulated scene at the simulator's true pose. ``--cameras usb`` and
``--cameras realsense`` read the rig's cameras live: each rig camera (and the GelSight) names its source
in its ``device`` field (an OpenCV index, a device path, a video file, or ``realsense``), and
``usb:NAME=DEVICE,...`` overrides or adds sources by rig camera name (``gelsight`` for the GelSight).
With ``realsense``, a rig camera with depth and no device is the RealSense. The session itself is
``vtloc.fusion.session.online.run_online``; its settings are ``configs/session/online.yaml``, recorded in
the log so that ``vtloc replay`` reproduces the run.

Every way out ends the process within seconds with one line and the documented exit code: 0 done; 1 a
lost or frozen controller, a protective stop or any other error, named; 130 Ctrl-C; 143 SIGTERM. stopL is
sent first and the log finished (marked partial when the session ended early). The process then ends at
once (``HARD_EXIT``): ur-rtde's threads, blocked on a dead socket, cannot hold up the exit.
"""

from __future__ import annotations

import argparse
import sys

from vtloc.fusion.cli.options import add_force, float_list, nonnegative_int, positive_float, positive_int
from vtloc.fusion.pipeline.frontend_choice import FRONTENDS_HELP, frontends_type

HARD_EXIT = True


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
    parser.add_argument("--goal", metavar="X,Y,Z", type=float_list(3, "X,Y,Z"),
                        help="initial goal in world metres (required for real cameras)")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the simulated scene")
    parser.add_argument("--waypoints", type=positive_int, default=100, help="waypoints of the approach")
    parser.add_argument("--approach-height", type=positive_float, default=0.6, metavar="M",
                        help="start this far above the goal (m)")
    parser.add_argument("--speed", type=positive_float, default=0.1, metavar="M/S", help="approach speed (m/s)")
    parser.add_argument("--dry-run", action="store_true", help="read and estimate, never command the arm")
    parser.add_argument("--frontends", type=frontends_type(allow_both=False), default=None,
                        help=FRONTENDS_HELP + "; default: the online profile's (improved). The log records it")
    parser.add_argument("--calibration-poses", type=int, default=None, metavar="N",
                        help="instead of the approach, record a hand-eye calibration session: N poses viewing the "
                             "calibration board, each checked against the workspace box, held --hold seconds")
    parser.add_argument("--board", default=None, metavar="SPEC",
                        help="with --calibration-poses: the board, charuco:COLSxROWS,SQUARE_MM,MARKER_MM,DICT "
                             "(default with --cameras sim: the scenario's)")
    parser.add_argument("--board-center", default=None, metavar="X,Y,Z[,YAW]",
                        help="with --calibration-poses: where the board lies face up (its centre, world m; its yaw, "
                             "degrees); default with --cameras sim: the scenario's")
    parser.add_argument("--hold", type=float, default=1.0, metavar="S",
                        help="with --calibration-poses: seconds held at each pose (default 1)")
    parser.add_argument("--out", required=True, metavar="LOG.mcap", help="the log to record")
    parser.add_argument("--json", metavar="PATH", help="write the final estimate as JSON ('-' for stdout)")
    parser.add_argument("--foxglove", nargs="?", const="127.0.0.1:8765", default=None, metavar="HOST:PORT",
                        help="also stream the session live to Foxglove through a WebSocket server (default "
                             "127.0.0.1:8765, loopback only unless a host is named); the log is the same")
    add_force(parser)


def _tty() -> bool:
    return sys.stderr is not None and sys.stderr.isatty()


def _status(line: str) -> None:
    """The live status line, on a terminal only (never into a log file or a pipe)."""
    if _tty():
        sys.stderr.write("\r" + line[:110].ljust(110))
        sys.stderr.flush()


def _stuck(cause: BaseException) -> None:
    """The way out blocked past its deadline: the one line, then the cause's exit code, at once."""
    import os

    from vtloc.fusion.robot.safety import exit_code

    code = exit_code(cause)
    head = f"vtloc: {cause}" if code != 1 else f"vtloc: error: {cause}"
    try:
        out = sys.stderr
        out.write(("\n" if _tty() else "") + head + "\n")
        out.flush()
    except Exception:  # stderr itself may be what is broken
        os.write(2, (head + "\n").encode(errors="replace"))
    os._exit(code)


def run(args: argparse.Namespace) -> int:
    if args.calibration_poses is not None:
        return _calibration(args)
    import numpy as np

    from vtloc.fusion.cli.native_stderr import native_stderr_as_debug

    with native_stderr_as_debug():
        return _run(args, np)


def _run(args: argparse.Namespace, np) -> int:
    from vtloc.frontends.core.errors import ConfigError
    from vtloc.frontends.core.outputs import check_outputs
    from vtloc.frontends.core.rig import load_rig
    from vtloc.frontends.objects.library import load_object
    from vtloc.fusion.eval.report import write_json
    from vtloc.fusion.session.online import OnlineRequest, run_online

    check_outputs((args.out, args.json), (args.rig, args.object), force=args.force)
    rig = load_rig(args.rig)
    obj = load_object(args.object)
    goal = None if args.goal is None else np.asarray(args.goal, dtype=np.float64)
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
                                foxglove=args.foxglove,
                                frontends=None if args.frontends is None else args.frontends[0])
        try:
            report = run_online(request, rig, obj, sensors=sensors, world=world,
                                sim_metadata=world.metadata() if world is not None else None, status=_status,
                                on_stuck=_stuck, force=args.force)
        finally:
            if _tty():
                sys.stderr.write("\n")
    except BaseException:
        world = None        # the process ends at once (HARD_EXIT): the renderer is not worth the wait
        raise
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
        write_json(args.json, summary, inputs=(args.out,), overwrite=args.force)
    return 0


def _board_pose(text: str, spec):
    """``X,Y,Z[,YAW]``: ``world_T_board`` of the board lying face up (its z into the table), centred there."""
    import math

    import numpy as np

    from vtloc.frontends.core.errors import ConfigError
    from vtloc.frontends.core.poses import make_pose

    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) not in (3, 4):
        raise ConfigError(f"--board-center {text!r}: expected X,Y,Z or X,Y,Z,YAW")
    yaw = math.radians(v[3]) if len(v) == 4 else 0.0
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.diag([1.0, -1.0, -1.0])
    return make_pose(R, np.array(v[:3]) - R @ spec.center_m)


def _calibration(args: argparse.Namespace) -> int:
    from vtloc.frontends.core.charuco import BoardSpec
    from vtloc.frontends.core.errors import ConfigError
    from vtloc.frontends.core.rig import load_rig
    from vtloc.fusion.session.calibration_run import CalibrationRunSettings, run_calibration_session

    if args.calibration_poses < 1:
        raise ConfigError(f"--calibration-poses {args.calibration_poses}: need at least one pose")
    rig = load_rig(args.rig)
    world = sensors = None
    settings = CalibrationRunSettings(poses=args.calibration_poses, hold_s=args.hold, seed=args.seed,
                                      exit_deadline_s=2.0)
    try:
        if args.cameras == "sim":
            from vtloc.sim.world.online_sensors import OnlineSensors
            from vtloc.sim.world.scenario import load_scenario
            from vtloc.sim.world.world import SimWorld

            scenario = load_scenario(args.scenario if args.scenario != "paper" else "handeye")
            if scenario.calibration is None:
                raise ConfigError(f"--scenario {scenario.name}: no calibration board in it (try --scenario handeye)")
            world = SimWorld(scenario, rig, scenario.object, seed=args.seed)
            rig, sensors = world.rig, OnlineSensors(world)
            spec = BoardSpec.parse(args.board) if args.board else scenario.calibration.spec()
            world_T_board = world.world_T_board
            metadata = world.metadata()
        else:
            if not (args.board and args.board_center):
                raise ConfigError("--calibration-poses with real cameras needs --board and --board-center")
            spec = BoardSpec.parse(args.board)
            world_T_board = _board_pose(args.board_center, spec)
            metadata = None
        if args.board_center and args.cameras == "sim":   # plan for another place than the board's (a test)
            world_T_board = _board_pose(args.board_center, spec)
        try:
            result = run_calibration_session(args.robot, args.out, rig, world_T_board, spec, settings,
                                             cameras=args.cameras, dry_run=args.dry_run, sensors=sensors, world=world,
                                             metadata=metadata, status=_status)
        finally:
            sys.stderr.write("\n")
    finally:
        if world is not None:
            world.close()
    what = "read (dry run, nothing sent)" if result.dry_run else "recorded"
    print(f"calibration session {what}: {result.poses_done} of {len(result.poses)} poses, log {args.out}")
    if args.json:
        from vtloc.fusion.eval.report import write_json

        write_json(args.json, result)
    return 0
