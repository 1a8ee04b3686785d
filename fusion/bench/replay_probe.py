"""One replay in a process of its own, for ``vtloc bench speed``: its wall and CPU time, and the peak
resident memory of the process, which is what ``vtloc replay`` needs on that log.

``python -m vtloc.fusion.bench.replay_probe LOG OUT [--modes M] [--batch] [--object NAME]`` imports what
replay imports lazily first (``import_s``, a one-time cost of the command, kept out of the clock), then
replays, and prints one line of JSON: the replay's summary, ``wall_s``, ``cpu_s`` (process CPU, all
threads), ``import_s`` and ``peak_rss_mb``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import resource
import sys
import time

# what replay imports lazily; imported before the clock starts
REPLAY_MODULES = ("vtloc.fusion.session.replay", "vtloc.fusion.pipeline.pipeline",
                  "vtloc.fusion.log.reader", "vtloc.fusion.log.writer", "vtloc.fusion.eval.metrics",
                  "vtloc.frontends.poe.improved", "vtloc.frontends.edges.improved", "vtloc.frontends.tactile.align",
                  "vtloc.frontends.tactile.paper", "vtloc.frontends.gelsight.reconstruct",
                  "vtloc.frontends.gelsight.calibration", "vtloc.frontends.objects.library")


def peak_rss_mb() -> float:
    """This process's peak resident set so far, in MB (Linux reports KB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="replay_probe")
    parser.add_argument("log")
    parser.add_argument("out")
    parser.add_argument("--modes", default=None)
    parser.add_argument("--batch", action="store_true")
    parser.add_argument("--object", default=None)
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    for name in REPLAY_MODULES:
        importlib.import_module(name)
    import_s = time.perf_counter() - t0
    from vtloc.fusion.estimator.estimator import parse_modes
    from vtloc.fusion.eval.report import dumps
    from vtloc.fusion.session.replay import replay_log

    modes = parse_modes(args.modes) if args.modes else None
    w0, c0 = time.perf_counter(), time.process_time()
    summary = replay_log(args.log, args.out, batch=args.batch, modes=modes, object_name=args.object).to_json()
    wall_s, cpu_s = time.perf_counter() - w0, time.process_time() - c0
    out = {"summary": summary, "wall_s": wall_s, "cpu_s": cpu_s, "import_s": import_s, "peak_rss_mb": peak_rss_mb()}
    sys.stdout.write(dumps(json.loads(dumps(out)), indent=None) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
