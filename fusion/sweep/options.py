"""The options every sweeping command shares: ``--workers``, ``--ray`` and ``--resume``."""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from vtloc.frontends.core.errors import ConfigError


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def add_sweep_arguments(parser: argparse.ArgumentParser, what: str = "trials") -> None:
    parser.add_argument("--workers", type=_positive_int, default=1, metavar="N",
                        help=f"run the {what} as Ray tasks, N at a time (default 1: one after another in this "
                             f"process); the results are the same whatever N. Needs the cluster extra")
    parser.add_argument("--ray", metavar="ADDRESS", default=None,
                        help="join this Ray cluster instead of starting a local Ray (its nodes need vtloc "
                             "and the same Ray)")
    parser.add_argument("--resume", action="store_true",
                        help=f"keep the finished {what} of an interrupted run in --json PATH and run only the "
                             "others (the same arguments are required)")


@dataclass(frozen=True)
class SweepOptions:
    workers: int = 1
    ray_address: str | None = None
    resume: bool = False

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> SweepOptions:
        return cls(getattr(args, "workers", 1) or 1, getattr(args, "ray", None), bool(getattr(args, "resume", False)))

    def check(self, json_path) -> None:
        """ConfigError when these options cannot run: ``--resume`` without a file, Ray needed but absent."""
        if self.resume and (json_path is None or str(json_path) == "-"):
            raise ConfigError("--resume needs --json PATH (the file an interrupted run was streaming to)")
        if self.workers > 1 or self.ray_address:
            from vtloc.fusion.sweep.ray_backend import import_ray

            import_ray()


def sweep_from_args(args: argparse.Namespace, trials, plan_args: dict, *, desc: str, document=None):
    """``engine.run_sweep`` with a command's ``--workers``, ``--ray``, ``--resume`` and ``--json``."""
    from vtloc.fusion.sweep.engine import run_sweep

    options = SweepOptions.from_args(args)
    json_path = getattr(args, "json", None)
    options.check(json_path)
    return run_sweep(trials, workers=options.workers, ray_address=options.ray_address, json_path=json_path,
                     plan_args=plan_args, resume=options.resume, document=document, desc=desc)
