"""``vtloc demo``: the main job on the embedded default.

A simulated approach to the procedural box cutter (the ``paper`` scenario: goal off by up to 10 cm, wrist
play, sensor noise), with the fused servo (the goal from the fused object pose and the default contact
point, replanned at waypoints 40 and 80; the POE correction while vision is not yet trusted), the touch,
and the final estimates of ``vision``, ``sequential`` and ``fused`` scored against the truth in the
world and the contact frame (``vtloc.fusion.session.demo``).

Writes, into ``--out-dir`` (default ``./vtloc_demo``): ``fused.mcap`` (open it in Foxglove), ``report.png``
and ``contact_sheet.png``. It needs no downloads: the object is procedural and the GelSight calibration
ships with ``taxim``. A bad estimate is reported in the table (and an unconstrained one said to be so),
never a crash.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from vtloc.fusion.pipeline.frontend_choice import FRONTENDS_HELP, frontends_type, parse_frontend_sets


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out-dir", type=Path, default=Path("vtloc_demo"),
                        help="where to write (default: ./vtloc_demo)")
    parser.add_argument("--object", default="box_cutter", help="object name, ycb:<id>, object YAML or mesh file")
    parser.add_argument("--scenario", default="paper", help="scenario name or YAML path (default: paper)")
    parser.add_argument("--seed", type=int, default=0, help="run seed (default: 0)")
    parser.add_argument("--contact", default=None, metavar="NAME|X,Y",
                        help="where to touch: one of the object's named contacts, or x,y in mm in the object frame "
                             "(the surface straight below); default: the object's own contact point")
    parser.add_argument("--open-loop", action="store_true",
                        help="keep the erroneous goal to the end (by default the fused servo corrects it)")
    parser.add_argument("--frontends", type=frontends_type(), default=parse_frontend_sets("both"),
                        help=FRONTENDS_HELP + ", or both (default): the paper's and the improved ones side by side "
                             "on the same approach (improved drives the servo)")
    parser.add_argument("--json", metavar="PATH", help="also write the run summary as JSON (- = stdout)")


def run(args: argparse.Namespace) -> int:
    from vtloc.fusion.eval.report import markdown_table, write_json
    from vtloc.fusion.session.demo import error_rows, run_demo

    demo = run_demo(args.out_dir, args.object, args.scenario, args.seed, progress=args.json != "-",
                    servo=not args.open_loop, frontends=args.frontends,
                    contact=args.contact)
    result = demo.session
    if args.json != "-":
        headers, rows = error_rows(result)
        print(f"vtloc demo: {result.object}, scenario {result.scenario} (hand at {demo.hand_speed_mps:g} m/s), "
              f"seed {result.seed}, "
              f"{'fused servo' if not args.open_loop else 'open loop'}; {result.wall_s:.0f} s")
        print(markdown_table(headers, rows))
        symmetry = result.scores.get("symmetry", "none")
        if symmetry != "none":
            print(f"symmetry: {symmetry}; errors are to the nearest equivalent pose (raw: symmetry ignored); the "
                  f"pose reported is one representative")
        if "final_xy_error_mm" in result.servo:
            print(f"servo: final lateral contact error {result.servo['final_xy_error_mm']:.2f} mm"
                  + (f" (raw {result.servo['final_xy_error_mm_raw']:.2f} mm, to the contact itself)"
                     if symmetry != "none" and "final_xy_error_mm_raw" in result.servo else ""))
        for name, entry in result.by_frontends.items():
            for t in entry["diagnostics"]["touches"]:
                for mode, d in t["decisions"].items():
                    print(f"touch ({name} frontends), {mode}: {d.get('reason', '')}")
        if not result.final["fused"].constrained:
            print("the fused estimate is NOT constrained: nothing localized the object")
        print(f"wrote {demo.log_path}, {demo.report_png} and {demo.contact_sheet}")
    if args.json:
        write_json(args.json, demo.summary())
    return 0
