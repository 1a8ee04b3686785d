"""``vtloc calibrate-hand-eye LOG --board SPEC --rig RIG.yaml --camera NAME|all --out NEW_RIG.yaml``.

The hand views a ChArUco board fixed on the table from 15–40 poses, holding still at each
(``vtloc run --calibration-poses N`` plans and records such a session). Each camera's ``hand_T_cam`` is
calibrated (``vtloc.fusion.calibrate.hand_eye``) and written, with its σ in ``calibration_uncertainty``,
into a copy of the rig; the intrinsics are refined too unless ``--fixed-intrinsics``. The residuals of
every view go to ``--report PNG`` (default: beside the output) and ``--json``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, help="the recorded calibration session (MCAP)")
    parser.add_argument("--board", required=True, metavar="SPEC",
                        help="the board: charuco:COLSxROWS,SQUARE_MM,MARKER_MM,DICT, e.g. "
                             "charuco:9x7,30,22,DICT_4X4_50")
    parser.add_argument("--rig", default=None, metavar="RIG.yaml",
                        help="the rig to calibrate (its intrinsics and latencies are used); default: the log's")
    parser.add_argument("--camera", default="all", metavar="NAME|all", help="the camera(s) to calibrate")
    parser.add_argument("--out", type=Path, required=True, metavar="NEW_RIG.yaml", help="the calibrated rig")
    parser.add_argument("--fixed-intrinsics", action="store_true",
                        help="keep the rig's intrinsics (default: refine fx, fy, cx, cy with the mounts)")
    parser.add_argument("--max-latency-ms", type=float, default=None, metavar="MS",
                        help="frames may be stamped up to this late (default: the rig's latency + 3σ)")
    parser.add_argument("--report", type=Path, default=None, metavar="PNG",
                        help="the residuals per view (default: NEW_RIG.png beside --out)")
    parser.add_argument("--json", metavar="PATH", help="write the calibration and every view as JSON (- = stdout)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    import numpy as np
    from tqdm import tqdm

    from vtloc.frontends.core.charuco import BoardSpec
    from vtloc.fusion.calibrate.hand_eye import HandEyeSettings, calibrate_hand_eye
    from vtloc.fusion.calibrate.inputs import resolve_cameras, resolve_rig
    from vtloc.fusion.calibrate.report import hand_eye_summary, write_hand_eye_png
    from vtloc.fusion.calibrate.rig_out import pose_config, with_hand_eye, write_rig
    from vtloc.fusion.eval.report import markdown_table, write_json

    spec = BoardSpec.parse(args.board)
    rig = resolve_rig(args.log, args.rig)
    cameras = resolve_cameras(rig, args.camera)
    settings = HandEyeSettings(refine_intrinsics=not args.fixed_intrinsics, max_latency_ms=args.max_latency_ms)
    bar = tqdm(desc="board detection", unit="frame", disable=args.no_progress or not sys.stderr.isatty(), leave=False)
    try:
        result = calibrate_hand_eye(args.log, spec, rig, cameras, settings, progress=bar.update)
    finally:
        bar.close()
    out_rig = with_hand_eye(rig, result)
    write_rig(out_rig, args.out, header=f"calibrated by vtloc calibrate-hand-eye from {args.log} ({spec})")
    report = args.report or args.out.with_suffix(".png")
    write_hand_eye_png(report, result)
    summary = hand_eye_summary(result, rig)
    if args.json != "-":
        rows = []
        for name, c in result.cameras.items():
            p = pose_config(c.hand_T_cam)
            cam = summary["cameras"][name]
            rows.append([name, c.used_views, " ".join(f"{1e3 * v:+.2f}" for v in p.translation_m),
                         " ".join(f"{v:+.3f}" for v in p.rpy_deg), f"{np.max(c.sigma_mm):.3f}",
                         f"{np.max(c.sigma_deg):.4f}",
                         f"{cam['moved_from_rig_mm']:.2f} / {cam['moved_from_rig_deg']:.3f}",
                         f"{c.sigma_px:.3f}"])
        print(markdown_table(["camera", "views", "hand_T_cam xyz (mm)", "rpy (deg)", "σ mm", "σ deg",
                              "moved (mm / deg)", "pixel σ"], rows))
        for name, c in result.cameras.items():
            forms = [[f["method"], f["board_scatter_mm"], f.get("from_refined_mm", float("nan")),
                      f.get("from_refined_deg", float("nan"))] for f in summary["cameras"][name]["closed_forms"]]
            print(f"\n{name}: closed forms (board scatter: how still each makes the board; the best starts the "
                  "refinement)")
            print(markdown_table(["method", "board scatter (mm)", "from refined (mm)", "from refined (deg)"], forms))
            for v in c.views:
                if v.dropped:
                    print(f"  view {v.hold} dropped: {v.dropped}")
        print(f"\nwrote {args.out} and {report}")
    if args.json:
        write_json(args.json, summary)
    return 0
