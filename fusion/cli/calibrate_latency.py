"""``vtloc calibrate-latency LOG --board SPEC --out NEW_RIG.yaml``: each stream's latency against the robot.

Each camera's (``--board``: its views while the hand moves, against forward kinematics; the mounts come
from a hand-eye solve of the same session) and the GelSight's (its presses: touches at a steady speed
with a press and a lift) time offset, with σ, written into the rig's ``calibration_uncertainty``
(``latency_ms``, ``latency_sigma_ms``). Without ``--board`` only the GelSight is calibrated.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, help="a recorded calibration session (MCAP)")
    parser.add_argument("--board", default=None, metavar="SPEC",
                        help="the board the cameras see: charuco:COLSxROWS,SQUARE_MM,MARKER_MM,DICT (without it: "
                             "the GelSight only)")
    parser.add_argument("--rig", default=None, metavar="RIG.yaml", help="the rig (default: the log's)")
    parser.add_argument("--camera", default="all", metavar="NAME|all", help="the camera(s) to calibrate")
    parser.add_argument("--no-gelsight", action="store_true", help="leave the GelSight's latency as it is")
    parser.add_argument("--out", type=Path, required=True, metavar="NEW_RIG.yaml", help="the rig with the latencies")
    parser.add_argument("--json", metavar="PATH", help="write the estimates as JSON (- = stdout)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from vtloc.frontends.core.charuco import BoardSpec
    from vtloc.frontends.core.errors import InputError
    from vtloc.fusion.calibrate.inputs import resolve_cameras, resolve_rig
    from vtloc.fusion.calibrate.latencies import calibrate_latencies
    from vtloc.fusion.calibrate.rig_out import with_latencies, write_rig
    from vtloc.fusion.eval.report import markdown_table, write_json

    spec = BoardSpec.parse(args.board) if args.board else None
    rig = resolve_rig(args.log, args.rig)
    cameras = resolve_cameras(rig, args.camera) if spec is not None else []
    bar = tqdm(desc="board detection", unit="frame", disable=args.no_progress or not sys.stderr.isatty(), leave=False)
    try:
        result = calibrate_latencies(args.log, spec or BoardSpec(3, 3, 2, 1, "DICT_4X4_50"), rig, cameras,
                                     gelsight=not args.no_gelsight, progress=bar.update)
    finally:
        bar.close()
    if not result.estimates:
        why = "; ".join(f"{k}: {v}" for k, v in result.skipped.items()) or "nothing to calibrate"
        raise InputError(f"no latency could be estimated ({why})" + ("" if spec else "; cameras need --board"))
    write_rig(with_latencies(rig, result.estimates), args.out,
              header=f"latencies calibrated by vtloc calibrate-latency from {args.log}")
    if args.json != "-":
        rows = [[name, f"{e.latency_ms:.2f}", f"{e.sigma_ms:.2f}", e.frames, e.groups]
                for name, e in result.estimates.items()]
        print(markdown_table(["stream", "latency (ms)", "σ (ms)", "frames", "moves / presses"], rows))
        for name, why in result.skipped.items():
            print(f"{name}: not calibrated: {why}")
        print(f"\nwrote {args.out}")
    if args.json:
        write_json(args.json, {"estimates": result.estimates, "skipped": result.skipped})
    return 0
