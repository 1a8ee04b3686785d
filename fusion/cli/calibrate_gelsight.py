"""``vtloc calibrate-gelsight PRESSES --ball-radius-mm R --pixmm P --out CALIB``: fit a GelSight calibration.

PRESSES is a dataPack-style npz (Taxim's format, BGR images, centres as (col, row)) or a folder of images
with ``circles.csv`` and ``background.png`` (see ``vtloc.frontends.gelsight.presses``). The output npz holds
the MLP and the lookup table; ``--method`` picks which one is used by default. Point the rig config's
``gelsight.calibration`` at the file to use it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from vtloc.fusion.cli.options import add_force, nonnegative_int, positive_float, positive_int


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("presses", type=Path, help="dataPack-style npz, or a folder with circles.csv")
    parser.add_argument("--ball-radius-mm", type=positive_float, required=True,
                        help="radius of the pressed ball (mm)")
    parser.add_argument("--pixmm", type=positive_float, required=True, help="mm per pixel of the sensor image")
    parser.add_argument("--out", type=Path, required=True, help="calibration file to write (.npz)")
    parser.add_argument("--method", choices=("mlp", "lut"), default="mlp", help="the default model in the file")
    parser.add_argument("--rgb", action="store_true", help="the npz images are RGB, not BGR as Taxim's are")
    parser.add_argument("--seed", type=nonnegative_int, default=0)
    parser.add_argument("--max-iter", type=positive_int, default=300, help="L-BFGS iterations of the MLP fit")
    parser.add_argument("--json", default=None, metavar="PATH", help="write a fit summary as JSON ('-' = stdout)")
    add_force(parser)


def run(args: argparse.Namespace) -> int:
    import time

    from vtloc.frontends.core.outputs import check_outputs
    from vtloc.frontends.gelsight.calibration import fit_calibration
    from vtloc.frontends.gelsight.presses import load_presses
    from vtloc.fusion.eval.report import write_json

    check_outputs((args.out, args.json), (args.presses,), force=args.force)
    presses = load_presses(args.presses, args.ball_radius_mm, args.pixmm, bgr=not args.rgb)
    t0 = time.perf_counter()
    calib = fit_calibration(presses, method=args.method, seed=args.seed, max_iter=args.max_iter, both=True,
                            source=str(args.presses))
    fit_s = time.perf_counter() - t0
    calib.save(args.out, inputs=(args.presses,), overwrite=args.force)
    h, w = presses.shape
    print(f"fitted {args.method} calibration on {len(presses)} presses ({w}x{h}) in {fit_s:.1f} s -> {args.out}")
    if args.json:
        write_json(args.json, {"out": str(args.out), "method": args.method, "n_presses": len(presses),
                               "width": w, "height": h, "fit_s": fit_s, "ball_radius_mm": args.ball_radius_mm,
                               "pixmm": args.pixmm}, inputs=(args.presses, args.out), overwrite=args.force)
    return 0
