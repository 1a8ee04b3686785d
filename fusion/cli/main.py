"""The ``vtloc`` command line: one entry point with subcommands.

Commands and benches are registered lazily by module name, so ``vtloc --help`` stays fast and heavy
imports happen only inside a command's ``run``. A command module defines
``add_arguments(parser) -> None`` and ``run(args) -> int``. Exit codes: 0 ok, 1 a vtloc error (one line
``vtloc: error: ...`` on stderr, a traceback only with ``-v``), 2 usage, 130 interrupted, 141 when stdout is
closed early.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback

# name -> (module, one-line help). Add one line per command.
COMMANDS: dict[str, tuple[str, str]] = {
    "sim-controller": ("vtloc.fusion.cli.sim_controller",
                       "a UR controller simulator on loopback, for vtloc run without a robot"),
    "run": ("vtloc.fusion.cli.run", "the online session on a UR robot or the controller simulator, recorded to MCAP"),
    "inspect": ("vtloc.fusion.cli.inspect", "summarize an MCAP log: topics, counts, time range, rig, problems"),
    "calibrate-gelsight": ("vtloc.fusion.cli.calibrate_gelsight", "fit a GelSight calibration from ball presses"),
    "calibrate-hand-eye": ("vtloc.fusion.cli.calibrate_hand_eye",
                           "each camera's hand_T_cam (and intrinsics) from a session of ChArUco board views"),
    "calibrate-latency": ("vtloc.fusion.cli.calibrate_latency",
                          "each camera's and the GelSight's stream latency against the robot states"),
    "calibrate-gel-mount": ("vtloc.fusion.cli.calibrate_gel_mount",
                            "hand_T_gel from touches of an object at a known pose"),
    "tactile": ("vtloc.fusion.cli.tactile", "reconstruct one GelSight image: depth, normals, contact mask, shaded PNG"),
    "sim": ("vtloc.fusion.cli.sim", "simulate one approach (cameras, robot, GelSight, ground truth) into an MCAP log"),
    "demo": ("vtloc.fusion.cli.demo",
             "the main job on the default: fused servo, touch, truth vs vision/sequential/fused, MCAP + PNG"),
    "replay": ("vtloc.fusion.cli.replay",
               "the fused estimator on a recorded log: estimates into a new MCAP, summary, JSON"),
}

# name -> (module, one-line help); run as `vtloc bench NAME`.
BENCHES: dict[str, tuple[str, str]] = {
    "tactile-real": ("vtloc.fusion.bench.tactile_real",
                     "GelSight reconstruction on the 48 real ball presses (4-fold CV)"),
    "tactile": ("vtloc.fusion.bench.tactile",
                "tactile alignment on simulated touches by patch class, paper vs improved"),
    "edges": ("vtloc.fusion.bench.edges", "edge-based object pose: the paper's method against the improved one"),
    "isam": ("vtloc.fusion.bench.isam", "estimator iSAM2 update time per keyframe at 100 and 1,000 keyframes"),
    "poe": ("vtloc.fusion.bench.poe", "POE std against the window of hand travel, paper's method vs improved"),
    "servo": ("vtloc.fusion.bench.servo", "final contact error of the closed-loop approach from ±10 cm goal errors"),
    "accuracy": ("vtloc.fusion.bench.accuracy",
                 "vision, sequential and fused against the truth, world and contact frames"),
    "calibration": ("vtloc.fusion.bench.calibration",
                    "hand-eye, latencies and gel mount against the truth over seeded sim calibration sessions"),
    "speed": ("vtloc.fusion.bench.speed",
              "per-stage time (POE, edges, iSAM2), paper vs improved, and the replay real-time factor"),
}


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("vtloc")
    except metadata.PackageNotFoundError:
        return "unknown"


def _add_verbose(parser: argparse.ArgumentParser, default) -> None:
    parser.add_argument("-v", "--verbose", action="count", default=default,
                        help="more log output (-v info, -vv debug and tracebacks)")


def _add_module_parser(sub, name: str, module: str, help_text: str, load: bool) -> None:
    """A subcommand; its module is imported (for its arguments) only when it is the one being run."""
    parser = sub.add_parser(name, help=help_text, description=help_text)
    _add_verbose(parser, argparse.SUPPRESS)
    if load:
        importlib.import_module(module).add_arguments(parser)
    parser.set_defaults(_module=module)


def _positionals(argv: list[str]) -> list[str]:
    """The leading words that pick a command (root and group options take no values)."""
    words = []
    for token in argv:
        if token == "--":
            break
        if not token.startswith("-"):
            words.append(token)
            if len(words) == 2:
                break
    return words


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser. With ``argv``, only the command it names has its module imported;
    without, every registered command and bench is loaded (as the tests do to check them all)."""
    words = None if argv is None else _positionals(argv)
    parser = argparse.ArgumentParser(
        prog="vtloc",
        description="Visuo-tactile object localization: hand cameras and a GelSight fused in GTSAM.")
    _add_verbose(parser, 0)
    parser.add_argument("--version", action="version", version=f"vtloc {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        _add_module_parser(sub, name, module, help_text, load=words is None or words[:1] == [name])
    bench = sub.add_parser("bench", help="run a benchmark (vtloc bench lists them)",
                           description="Benchmarks: each prints a markdown table and may write JSON and plots.")
    _add_verbose(bench, argparse.SUPPRESS)
    bench_sub = bench.add_subparsers(dest="bench", metavar="BENCH")
    for name, (module, help_text) in BENCHES.items():
        _add_module_parser(bench_sub, name, module, help_text, load=words is None or words == ["bench", name])
    return parser


def _list_benches() -> int:
    if not BENCHES:
        print("no benchmarks are registered yet")
        return 0
    width = max(len(n) for n in BENCHES)
    print("available benchmarks (run: vtloc bench NAME --help):")
    for name, (_module, help_text) in BENCHES.items():
        print(f"  {name:<{width}}  {help_text}")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    from vtloc.fusion.cli import log_setup

    log_setup.configure(args.verbose)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    if args.command == "bench" and getattr(args, "_module", None) is None:
        return _list_benches()
    from vtloc.frontends.core.errors import VtlocError

    try:
        return int(importlib.import_module(args._module).run(args))
    except VtlocError as exc:
        if args.verbose:
            traceback.print_exc()
        print(f"vtloc: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("vtloc: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader of our stdout went away (`vtloc inspect LOG | head`): stop quietly, as SIGPIPE would
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
