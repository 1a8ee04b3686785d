"""``vtloc sim-controller``: a UR controller simulator on a loopback address, until Ctrl-C."""

from __future__ import annotations

import argparse
import ipaddress

from vtloc.fusion.cli.options import float_list, nonnegative_float, nonnegative_int


def loopback_ipv4(text: str) -> str:
    """``--address``: an IPv4 loopback address (127.x.x.x), the only kind the simulator serves on."""
    try:
        address = ipaddress.ip_address(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an IP address: {text!r}") from None
    if address.version != 4 or not address.is_loopback:
        raise argparse.ArgumentTypeError(f"the simulator serves on IPv4 loopback only (127.x.x.x), not {text!r}")
    return text


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--address", type=loopback_ipv4, default="127.0.0.2",
                        help="loopback address to serve on (127.0.0.x)")
    parser.add_argument("--start", metavar="X,Y,Z,RX,RY,RZ", type=float_list(6, "X,Y,Z,RX,RY,RZ"),
                        help="start TCP pose, ur-rtde axis-angle (m, rad)")
    parser.add_argument("--play-deg", type=nonnegative_float, default=0.0,
                        help="wrist play applied to the true pose (deg)")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the play")


def run(args: argparse.Namespace) -> int:
    import time

    import numpy as np

    from vtloc.frontends.core.errors import ConfigError
    from vtloc.sim.ur.controller import ControllerSim

    start = args.start or (0.0, -0.4, 1.0, np.pi, 0.0, 0.0)
    try:
        sim = ControllerSim(args.address, start_pose6=start, play_deg=args.play_deg, seed=args.seed)
        sim.start()
    except (ValueError, RuntimeError) as exc:
        raise ConfigError(f"controller simulator on {args.address}: {exc}") from exc
    try:
        print(f"UR controller simulator serving RTDE, dashboard and script ports on {args.address}; Ctrl-C stops it",
              flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            print("stopping")
    finally:
        sim.stop()
    return 0
