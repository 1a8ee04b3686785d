"""The ``vtloc`` command line: one entry point with subcommands.

Commands and benches are registered lazily by module name, so ``vtloc --help`` stays fast and heavy
imports happen only inside a command's ``run``. A command module defines
``add_arguments(parser) -> None`` and ``run(args) -> int``; one that sets ``HARD_EXIT = True`` (the online
session) ends the process with ``os._exit`` once its cleanup is done, so that a client library blocked on
a dead socket cannot hold up the exit in the interpreter's teardown.

Every failure ends in one line on stderr and an exit code: 0 ok; 1 a vtloc error (``vtloc: error: ...``,
naming the file or the cause), a write error (a full disk, a read-only or unwritable path, a closed
stream) or an internal error; 2 usage; 130 SIGINT and 143 SIGTERM (``vtloc: interrupted by ...``); 141
when the reader of stdout goes away. ``-v`` adds the chain of causes, ``-vv`` the traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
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
              "per-stage time (POE, edges, tactile, iSAM2), paper vs improved, and the replay real-time factor"),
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


def _causes(exc: BaseException) -> list[str]:
    out, seen = [], {id(exc)}
    cause = exc.__cause__ or exc.__context__
    while cause is not None and id(cause) not in seen:
        seen.add(id(cause))
        out.append(f"vtloc:   caused by {type(cause).__name__}: {cause}")
        cause = cause.__cause__ or cause.__context__
    return out


def _say(verbose: int, line: str, exc: BaseException | None = None) -> None:
    """The one line of a failure; ``-v`` adds the causes, ``-vv`` the traceback."""
    if exc is not None and verbose >= 2:
        traceback.print_exception(exc)
    print(line, file=sys.stderr)
    if exc is not None and verbose == 1:
        for cause in _causes(exc):
            print(cause, file=sys.stderr)
    sys.stderr.flush()


def _os_error_line(exc: OSError) -> str:
    where = exc.filename if exc.filename is not None else "output"
    if isinstance(exc, BrokenPipeError) or exc.errno is None:
        return f"vtloc: error: {where}: {exc}"
    return f"vtloc: error: {where}: {exc.strerror or exc}"


def _quiet_stdout() -> None:
    """stdout failed (a closed pipe, a full disk): point it at /dev/null so that the interpreter's final
    flush does not fail again with a second message."""
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass


def _run(args) -> int:
    from vtloc.frontends.core.errors import VtlocError

    verbose = args.verbose
    try:
        code = int(importlib.import_module(args._module).run(args))
        if sys.stdout is not None:
            sys.stdout.flush()          # a full disk under `> out.txt` shows here, not at exit
        return code
    except VtlocError as exc:
        _say(verbose, f"vtloc: error: {exc}", exc)
        return 1
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", int(signal.SIGINT))
        _say(verbose, f"vtloc: {exc}" if str(exc) else "vtloc: interrupted by SIGINT", exc)
        return 128 + signum
    except BrokenPipeError:
        # the reader of our stdout went away (`vtloc inspect LOG | head`): stop quietly, as SIGPIPE would
        _quiet_stdout()
        return 141
    except OSError as exc:
        if exc.filename is None:
            _quiet_stdout()
        _say(verbose, _os_error_line(exc), exc)
        return 1
    except (MemoryError, RecursionError) as exc:
        _say(verbose, f"vtloc: error: out of {'memory' if isinstance(exc, MemoryError) else 'stack'} "
                      f"({type(exc).__name__})", exc)
        return 1
    except Exception as exc:
        _say(verbose, f"vtloc: error: internal error: {type(exc).__name__}: {exc} "
                              f"(please report it; -vv shows where)", exc)
        return 1


def main(argv: list[str] | None = None) -> int:
    from vtloc.frontends.core import interrupts

    as_program = argv is None
    argv = sys.argv[1:] if argv is None else list(argv)
    # SIGINT and SIGTERM raise Interrupted from here on: exits 130 and 143, with the files finished
    with interrupts.handle_signals():
        try:
            parser = build_parser(argv)        # imports the command's module: a Ctrl-C may land here too
            args = parser.parse_args(argv)
        except KeyboardInterrupt as exc:
            print(f"vtloc: {exc}" if str(exc) else "vtloc: interrupted by SIGINT", file=sys.stderr)
            return 128 + getattr(exc, "signum", int(signal.SIGINT))
        from vtloc.fusion.cli import log_setup

        log_setup.configure(args.verbose)
        if args.command is None:
            parser.print_help(sys.stderr)
            return 2
        if args.command == "bench" and getattr(args, "_module", None) is None:
            return _list_benches()
        _plain_numpy_scalars()
        code = _run(args)
    if as_program and getattr(importlib.import_module(args._module), "HARD_EXIT", False):
        _hard_exit(code)
    return code


def _plain_numpy_scalars() -> None:
    """Messages show numpy scalars as numbers (``130.0``), not as numpy 2 writes them (``np.float64(130.0)``)."""
    import numpy as np

    try:
        np.set_printoptions(legacy="1.25")
    except (ValueError, TypeError):  # numpy 1.x prints scalars plainly already
        pass


def _hard_exit(code: int) -> None:
    """End now, skipping the interpreter's teardown (see the module docstring); output flushed first."""
    import logging

    for stream in (sys.stdout, sys.stderr):
        try:
            if stream is not None:
                stream.flush()
        except (OSError, ValueError):
            pass
    logging.shutdown()
    os._exit(code)


if __name__ == "__main__":
    sys.exit(main())
