"""``vtloc replay LOG.mcap --out OUT.mcap``: the fused pipeline on a recorded log (``session.replay``).

The inputs are copied into OUT.mcap unchanged and the estimates (object pose and covariance per update,
POE overlays, the mesh at the final estimate) are written alongside, for Foxglove. ``--batch`` solves the
final estimate with Levenberg-Marquardt. ``--json`` writes the final fused estimate (``world_T_obj``, its
6×6 covariance, the predicted contact point), every mode's, the diagnostics (missing streams, gaps,
out-of-order records) and, when the log holds ground truth, the errors (``trans_mm``, ``rot_deg``).

The estimator and pipeline settings come from the log's ``vtloc_session`` metadata when a fused session
wrote it (so a replay reproduces the live run), else from ``configs/session/replay.yaml``.

``--out`` and ``--json`` must not be the input (whatever the path's spelling) nor each other; an existing
one is replaced only with ``--force``. Ctrl-C or SIGTERM leaves OUT.mcap marked partial (exit 130 or 143).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from vtloc.fusion.cli.options import add_force, positive_int
from vtloc.fusion.session.replay import COMPRESSIONS, DEFAULT_COMPRESSION


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, help="the recorded MCAP log")
    parser.add_argument("--out", type=Path, required=True, help="output MCAP: the inputs plus the estimates")
    parser.add_argument("--batch", action="store_true", help="final estimate by batch Levenberg-Marquardt")
    parser.add_argument("--object", default=None, help="object name or YAML (default: from the log's metadata)")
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


def parse_modes(text: str) -> tuple[str, ...]:
    """``--modes``: a comma list of estimator modes that includes ``fused``."""
    from vtloc.fusion.estimator.estimator import parse_modes as parse

    try:
        return parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from vtloc.frontends.core.outputs import check_outputs
    from vtloc.fusion.eval.report import write_json
    from vtloc.fusion.session.replay import replay_log

    inputs = (args.log, args.object)
    check_outputs((args.out, args.json), inputs, force=args.force)     # before the replay, not after it
    result = replay_log(args.log, args.out, batch=args.batch, object_name=args.object, progress=args.json != "-",
                        modes=args.modes, heading_workers=args.heading_workers, compression=args.compression,
                        overwrite=args.force)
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
        for line in summary["diagnostics"]["missing"]:
            print(f"  diagnostic: {line}")
    if args.json:
        write_json(args.json, summary, inputs=(args.log, args.out), overwrite=args.force)
    return 0
