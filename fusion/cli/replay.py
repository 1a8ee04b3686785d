"""``vtloc replay LOG.mcap --out OUT.mcap``: the fused pipeline on a recorded log (``session.replay``).

A ROS 2 bag replays the same way, read through a topic map (``--map``, default ``configs/ros2/default``);
``--ros2-out DIR`` also writes the estimates as a ROS 2 bag.

The inputs are copied into OUT.mcap unchanged and the estimates (object pose and covariance per update,
POE overlays, the mesh at the final estimate) are written alongside, for Foxglove. ``--batch`` solves the
final estimate with Levenberg-Marquardt. ``--json`` writes the final fused estimate (``world_T_obj``, its
6×6 covariance, the predicted contact point), every mode's, the diagnostics (missing streams, gaps,
out-of-order records) and, when the log holds ground truth, the errors (``trans_mm``, ``rot_deg``).

The estimator and pipeline settings come from the log's ``vtloc_session`` metadata when a fused session
wrote it (so a replay reproduces the live run), else from ``configs/session/replay.yaml``.

``--out`` and ``--json`` must not be the input (whatever the path's spelling) nor each other; an existing
one is replaced only with ``--force``. Ctrl-C or SIGTERM leaves OUT.mcap marked partial (exit 130 or 143).
Several logs, or a folder of them, with ``--out-dir DIR`` are replayed one by one or on Ray, with a summary
over them (``replay_many``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vtloc.fusion.cli.options import add_force, positive_int
from vtloc.fusion.session.replay import COMPRESSIONS, DEFAULT_COMPRESSION
from vtloc.fusion.sweep.options import add_sweep_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, help="the recorded MCAP log, or a ROS 2 bag (folder, .mcap or .db3); "
                                               "with --out-dir: or a folder of logs")
    parser.add_argument("more_logs", nargs="*", type=Path, metavar="LOG",
                        help="more logs or folders: all replayed into --out-dir, with a summary over them")
    parser.add_argument("--map", metavar="MAP", default=None,
                        help="topic map of a ROS 2 bag: a name in configs/ros2/ or a YAML path (default: default)")
    parser.add_argument("--ros2-out", metavar="DIR", type=Path, default=None,
                        help="also write the estimates as a ROS 2 bag into the new folder DIR (pose with "
                             "covariance, tf, mesh and contact markers)")
    parser.add_argument("--out", type=Path, default=None, help="output MCAP: the inputs plus the estimates")
    parser.add_argument("--out-dir", type=Path, default=None, metavar="DIR",
                        help="many logs: each replayed into DIR/<name>.replay.mcap (and .json)")
    parser.add_argument("--batch", action="store_true", help="final estimate by batch Levenberg-Marquardt")
    parser.add_argument("--object", default=None, help="object name or YAML (default: from the log's metadata)")
    parser.add_argument("--rig", default=None, metavar="RIG.yaml",
                        help="replay with this rig (a recalibrated one) instead of the rig the log records")
    parser.add_argument("--calibration-out", default=None, metavar="YAML",
                        help="write the self-calibrated numbers as rig-file YAML, ready to paste")
    parser.add_argument("--json", metavar="PATH", help="write the final estimate and errors as JSON (- = stdout)")
    parser.add_argument("--modes", type=parse_modes, default=None,
                        help="comma list of estimator modes to run, fused among them (default: "
                             "vision,sequential,fused); without sequential the paper's edge pose and tactile "
                             "aligner are skipped")
    parser.add_argument("--heading-workers", type=positive_int, default=None, metavar="N",
                        help="threads computing the POE headings ahead (default: one per CPU core, at most 4); "
                             "the estimate does not depend on it")
    parser.add_argument("--compression", choices=COMPRESSIONS, default=DEFAULT_COMPRESSION,
                        help="chunk compression of OUT (default lz4: about 3x less CPU than zstd when copying "
                             "the inputs, for files about 25%% larger)")
    add_force(parser)
    add_sweep_arguments(parser, "logs")


def parse_modes(text: str) -> tuple[str, ...]:
    """``--modes``: a comma list of estimator modes that includes ``fused``."""
    from vtloc.fusion.estimator.estimator import parse_modes as parse

    try:
        return parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    from vtloc.fusion.log.source import is_bag_folder

    if args.out_dir is not None or args.more_logs or (args.log.is_dir() and not is_bag_folder(args.log)):
        from vtloc.fusion.cli.replay_many import run_many

        return run_many(args)
    if args.out is None:
        print("vtloc replay: --out OUT.mcap is required (or --out-dir DIR to replay many logs)", file=sys.stderr)
        return 2
    import numpy as np

    from vtloc.frontends.core.outputs import check_outputs
    from vtloc.frontends.core.rig import load_rig
    from vtloc.fusion.eval.report import write_json
    from vtloc.fusion.session.replay import replay_log

    inputs = (args.log, args.object, args.rig)
    check_outputs((args.out, args.json, args.calibration_out), inputs, force=args.force)   # before the replay
    rig = load_rig(args.rig) if args.rig else None
    result = replay_log(args.log, args.out, batch=args.batch, object_name=args.object, progress=args.json != "-",
                        modes=args.modes, heading_workers=args.heading_workers, compression=args.compression,
                        topic_map=args.map, ros2_out=args.ros2_out, rig=rig, overwrite=args.force)
    summary = result.to_json()
    if args.json != "-":
        T = np.asarray(summary["world_T_obj"])
        sigma = np.sqrt(np.diag(np.asarray(summary["cov"])))
        print(f"replayed {args.log} -> {args.out} in {summary['wall_s']:.1f} s "
              f"({'batch' if args.batch else 'iSAM2'}; log {summary['log_duration_s'] or 0:.1f} s)")
        print(f"fused world_T_obj t = {np.round(1e3 * T[:3, 3], 2).tolist()} mm, "
              f"1σ t = {np.round(1e3 * sigma[3:], 3).tolist()} mm, constrained = {summary['constrained']}")
        if "trans_mm" in summary:
            for m, s in summary["scores"]["modes"].items():
                print(f"  {m:10s} error {s['world']['trans_mm']:.2f} mm, {s['world']['rot_deg']:.2f} deg (world)")
        if args.ros2_out:
            print(f"estimates also as a ROS 2 bag: {args.ros2_out}")
        for line in summary["diagnostics"]["missing"]:
            print(f"  diagnostic: {line}")
        for name, c in (summary.get("calibration") or {}).get("cameras", {}).items():
            print(f"  self-calibration {name}: latency {c['latency_ms']:.1f} ± {c['latency_sigma_ms']:.1f} ms, "
                  f"hand_T_cam corrected by {np.round(c['correction_mm'], 2).tolist()} mm, "
                  f"{c['correction_deg']:.2f} deg (1σ {np.round(c['sigma_mm'], 2).tolist()} mm)")
    if args.calibration_out and result.calibration:
        from vtloc.frontends.core.outputs import write_bytes

        write_bytes(args.calibration_out, result.rig_snippet().encode(), inputs=inputs, overwrite=args.force)
    if args.json:
        write_json(args.json, summary, inputs=(args.log, args.out), overwrite=args.force)
    return 0
