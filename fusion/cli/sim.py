"""``vtloc sim``: simulate one approach and write it to an MCAP log.

The log holds both cameras, the robot states (forward kinematics), the GelSight frames at contact and the
ground truth (true hand pose with play, object pose, GelSight contact geometry). Same seed, same log.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vtloc.fusion.cli.options import add_force, nonnegative_int, positive_int


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--object", default=None,
                        help="object name (configs/objects), ycb:<id>, an object YAML or a mesh file "
                             "(default: the scenario's object, box_cutter in the approach scenarios)")
    parser.add_argument("--scenario", default="paper",
                        help="scenario name (configs/scenarios) or YAML path (default: paper)")
    parser.add_argument("--seed", type=nonnegative_int, default=0,
                        help="run seed: goal error, play and noise (default: 0)")
    parser.add_argument("--out", type=Path, required=True, help="the MCAP log to write")
    parser.add_argument("--rig", default="ur5e_collocated", help="rig name (configs/rig) or YAML path")
    parser.add_argument("--placement", type=nonnegative_int, default=0,
                        help="index into the scenario's placements (0 = its main placement)")
    parser.add_argument("--oracle-replan-at", type=positive_int, default=None, metavar="K",
                        help="replan at waypoint K toward the true contact point (a perfect servo, from ground "
                             "truth), so that the touch lands on the object; default: open loop, where a goal off "
                             "by centimetres touches the table")
    parser.add_argument("--raw", action="store_true", help="store colour losslessly (RawImage) instead of JPEG")
    parser.add_argument("--json", metavar="PATH", help="also write the run summary as JSON (- = stdout)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_force(parser)


def run(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from vtloc.frontends.core.outputs import check_outputs
    from vtloc.fusion.eval.report import write_json
    from vtloc.fusion.session.sim import record_sim_run

    check_outputs((args.out, args.json), (args.object, args.scenario, args.rig), force=args.force)
    summary = record_sim_run(args.out, object_name=args.object, scenario=args.scenario, seed=args.seed,
                             rig=args.rig, placement_index=args.placement,
                             color_encoding="raw" if args.raw else "jpeg", progress=not args.no_progress,
                             oracle_replan_at=args.oracle_replan_at)
    counts = ", ".join(f"{n} {k}" for k, n in sorted(summary.counts.items()))
    if args.json != "-":
        print(f"wrote {summary.path}: {summary.object} / {summary.scenario} / seed {summary.seed}, "
              f"{summary.duration_s:.2f} s of sim time in {summary.wall_s:.1f} s ({counts})")
        if summary.object_mesh:
            print(f"a calibration session: the touched object's mesh is {summary.object_mesh}")
        else:
            ex, ey = summary.goal_error_xy_m
            print(f"planned goal off the contact point by ({ex * 1000:+.1f}, {ey * 1000:+.1f}) mm")
    if args.json:
        write_json(args.json, asdict(summary), inputs=(args.out,), overwrite=args.force)
    sys.stdout.flush()
    return 0
