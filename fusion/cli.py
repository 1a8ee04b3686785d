"""The ``vtloc`` command line: one entry point with subcommands (DESIGN §8.4).

Commands and benches are registered lazily by module name, so ``vtloc --help`` stays fast and heavy
imports happen only inside a command's ``run``. A command module defines
``add_arguments(parser) -> None`` and ``run(args) -> int``. Exit codes: 0 ok, 1 a vtloc error (one line
``vtloc: error: ...`` on stderr, a traceback only with ``-v``), 2 usage, 130 interrupted, 141 when stdout is closed early.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback

# name -> (module, one-line help). Add one line per command.
COMMANDS: dict[str, tuple[str, str]] = {
    "inspect": ("vtloc.fusion.cmd_inspect", "summarize an MCAP log: topics, counts, time range, rig, problems"),
}

# name -> (module, one-line help); run as `vtloc bench NAME`.
BENCHES: dict[str, tuple[str, str]] = {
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


def _add_module_parser(sub, name: str, module: str, help_text: str) -> None:
    parser = sub.add_parser(name, help=help_text, description=help_text)
    _add_verbose(parser, argparse.SUPPRESS)
    importlib.import_module(module).add_arguments(parser)
    parser.set_defaults(_module=module)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vtloc",
        description="Visuo-tactile object localization: hand cameras and a GelSight fused in GTSAM.")
    _add_verbose(parser, 0)
    parser.add_argument("--version", action="version", version=f"vtloc {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        _add_module_parser(sub, name, module, help_text)
    bench = sub.add_parser("bench", help="run a benchmark (vtloc bench lists them)",
                           description="Benchmarks: each prints a markdown table and may write JSON and plots.")
    _add_verbose(bench, argparse.SUPPRESS)
    bench_sub = bench.add_subparsers(dest="bench", metavar="BENCH")
    for name, (module, help_text) in BENCHES.items():
        _add_module_parser(bench_sub, name, module, help_text)
    bench.set_defaults(_bench_parser=bench)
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
    parser = build_parser()
    args = parser.parse_args(argv)
    from . import log_setup

    log_setup.configure(args.verbose)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    if args.command == "bench" and getattr(args, "_module", None) is None:
        return _list_benches()
    from vtloc.frontends.errors import VtlocError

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
