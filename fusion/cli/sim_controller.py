"""``vtloc sim-controller``: a UR controller simulator on a loopback address, until Ctrl-C."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--address", default="127.0.0.2", help="loopback address to serve on (127.0.0.x)")
    parser.add_argument("--start", metavar="X,Y,Z,RX,RY,RZ", help="start TCP pose, ur-rtde axis-angle (m, rad)")
    parser.add_argument("--play-deg", type=float, default=0.0, help="wrist play applied to the true pose (deg)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the play")


def run(args: argparse.Namespace) -> int:
    import time

    import numpy as np

    from vtloc.frontends.core.errors import ConfigError
    from vtloc.sim.ur.controller import ControllerSim

    start = (0.0, -0.4, 1.0, np.pi, 0.0, 0.0)
    if args.start:
        start = tuple(float(v) for v in args.start.split(","))
        if len(start) != 6:
            raise ConfigError(f"--start {args.start!r}: expected six values X,Y,Z,RX,RY,RZ")
    try:
        sim = ControllerSim(args.address, start_pose6=start, play_deg=args.play_deg, seed=args.seed)
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc
    with sim:
        print(f"UR controller simulator serving RTDE, dashboard and script ports on {args.address}; Ctrl-C stops it",
              flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            print("stopping")
    return 0
