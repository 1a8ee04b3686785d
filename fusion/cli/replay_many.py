"""``vtloc replay LOG... --out-dir DIR``: many logs replayed (``session.batch``), a summary table over them.

Each log goes to ``DIR/<name>.replay.mcap`` with its replay summary beside it (``.json``). The table gives
per mode the median, 95th percentile and worst world-frame error over the logs that hold truth, then the
failures by cause and the logs with problems (a truncated log is replayed up to its last intact chunk
and listed there). ``--workers N`` replays N logs at a time on Ray; ``--json`` is rewritten as each log
finishes and ``--resume`` skips the logs an interrupted run finished.
"""

from __future__ import annotations

import argparse
import sys


def run_many(args: argparse.Namespace) -> int:
    from vtloc.fusion.eval.report import markdown_table
    from vtloc.fusion.session.batch import BatchOptions, replay_logs
    from vtloc.fusion.sweep.document import write_document
    from vtloc.fusion.sweep.options import SweepOptions

    if args.out_dir is None:
        print("vtloc replay: several logs need --out-dir DIR (--out names one output)", file=sys.stderr)
        return 2
    if args.out is not None:
        print("vtloc replay: give --out for one log or --out-dir for many, not both", file=sys.stderr)
        return 2
    sweep = SweepOptions.from_args(args)
    sweep.check(args.json)
    options = BatchOptions(batch=args.batch, modes=args.modes, object_name=args.object,
                           compression=args.compression, heading_workers=args.heading_workers)
    done = replay_logs([args.log, *args.more_logs], args.out_dir, options, workers=sweep.workers,
                       ray_address=sweep.ray_address, json_path=args.json, resume=sweep.resume,
                       progress=args.json != "-")
    s = done.summary
    if args.json != "-":
        print(f"replayed {s['replayed']} of {s['logs']} logs into {args.out_dir} "
              f"({s['failed']} failed, {s['without_truth']} without truth)\n")
        rows = [[m, v["logs"], v["median_trans_mm"], v["p95_trans_mm"], v["worst_trans_mm"], v["median_rot_deg"],
                 v["p95_rot_deg"], v["worst_rot_deg"], v["worst_log"]] for m, v in s["modes"].items()]
        if rows:
            print(markdown_table(["mode", "logs", "median mm", "p95 mm", "worst mm", "median deg", "p95 deg",
                                  "worst deg", "worst log"], rows))
        for cause, entries in s["failures_by_cause"].items():
            print(f"\nfailed ({cause}): {len(entries)}")
            for e in entries:
                print(f"  {e['log']}: {e['cause']}")
        for log_path, problems in s["problems"].items():
            print(f"\nproblems in {log_path}:")
            for p in problems:
                print(f"  {p}")
        print(f"\n{done.sweep.describe().replace('trials', 'logs', 1)}")
    if args.json:
        write_document(args.json, done.document)
    return 0
