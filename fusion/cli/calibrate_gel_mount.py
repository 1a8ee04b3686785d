"""``vtloc calibrate-gel-mount LOG --object MESH --board SPEC --out NEW_RIG.yaml``: the GelSight's mount.

``hand_T_gel`` from at least three touches, at different places and tilts, of an object whose touched
features are spheres (a calibration ball, a block with domes) at a known pose
(``vtloc.fusion.calibrate.gel_mount``). By default the hand's pose at each touch is measured by the
cameras, which see the board while the gel presses (``--object-pose`` is then the object's pose on the
board); ``--reference fk`` takes forward kinematics instead (and the object's pose in the world). Use the
rig whose hand-eye and latencies are calibrated. Writes ``hand_T_gel`` and its σ into the rig.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, help="the recorded touches (MCAP)")
    parser.add_argument("--object", required=True, metavar="MESH",
                        help="the touched object: a mesh file in its own frame (STL, OBJ, PLY, GLB; metres) or an "
                             "object name")
    parser.add_argument("--object-pose", default=None, metavar="X,Y,Z,ROLL,PITCH,YAW",
                        help="the object's pose (m, extrinsic xyz degrees): on the board (vision reference) or in the "
                             "world (fk); default: from a simulated log's metadata")
    parser.add_argument("--board", default=None, metavar="SPEC", help="the board the cameras see (vision reference)")
    parser.add_argument("--reference", choices=("vision", "fk"), default="vision",
                        help="how the hand's pose at each touch is known (default: vision)")
    parser.add_argument("--rig", default=None, metavar="RIG.yaml", help="the calibrated rig (default: the log's)")
    parser.add_argument("--out", type=Path, required=True, metavar="NEW_RIG.yaml", help="the rig with the mount")
    parser.add_argument("--json", metavar="PATH", help="write the mount and every touch as JSON (- = stdout)")


def _pose(text: str):
    import numpy as np

    from vtloc.frontends.core.errors import ConfigError
    from vtloc.frontends.core.rig import PoseConfig

    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 6 or not np.all(np.isfinite(v)):
        raise ConfigError(f"--object-pose {text!r}: expected X,Y,Z,ROLL,PITCH,YAW (m, degrees)")
    return PoseConfig(tuple(v[:3]), tuple(v[3:])).matrix()


def _mesh(spec: str):
    from vtloc.frontends.objects.mesh_io import MESH_SUFFIXES, load_mesh

    if Path(spec).suffix.lower() in MESH_SUFFIXES:
        return load_mesh(spec)
    from vtloc.frontends.objects.library import load_object

    return load_object(spec).mesh


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from vtloc.frontends.core.charuco import BoardSpec
    from vtloc.frontends.core.errors import ConfigError
    from vtloc.fusion.calibrate.gel_mount import GelMountSettings, calibrate_gel_mount
    from vtloc.fusion.calibrate.inputs import resolve_rig
    from vtloc.fusion.calibrate.rig_out import pose_config, with_gel_mount, write_rig
    from vtloc.fusion.eval.report import markdown_table, write_json
    from vtloc.fusion.log.reader import LogReader

    spec = BoardSpec.parse(args.board) if args.board else None
    if args.reference == "vision" and spec is None:
        raise ConfigError("--reference vision needs --board (the cameras measure the hand through it); or give "
                          "--reference fk")
    rig = resolve_rig(args.log, args.rig)
    mesh = _mesh(args.object)
    if args.object_pose:
        pose = _pose(args.object_pose)
    else:
        key = "board_T_obj" if args.reference == "vision" else "world_T_obj"
        with LogReader(args.log) as reader:
            text = reader.metadata.get("sim", {}).get(key)
        if text is None:
            raise ConfigError(f"--object-pose: the log records no {key}; give the object's pose")
        pose = np.asarray(json.loads(text), dtype=np.float64)
    result = calibrate_gel_mount(args.log, mesh, pose, rig, spec, GelMountSettings(reference=args.reference))
    write_rig(with_gel_mount(rig, result), args.out, header=f"gel mount calibrated by vtloc calibrate-gel-mount "
                                                           f"from {args.log}")
    if args.json != "-":
        p = pose_config(result.hand_T_gel)
        print(markdown_table(["hand_T_gel xyz (mm)", "rpy (deg)", "σ mm", "σ deg", "touches used", "reference"],
                             [[" ".join(f"{1e3 * v:+.3f}" for v in p.translation_m),
                               " ".join(f"{v:+.3f}" for v in p.rpy_deg), f"{np.max(result.sigma_mm):.3f}",
                               f"{np.max(result.sigma_deg):.3f}",
                               sum(t.residual_mm is not None for t in result.touches), result.reference]]))
        for t in result.touches:
            state = f"dropped: {t.dropped}" if t.dropped else (
                f"{t.circles} circles, first depth {t.first_depth_mm:.3f} mm" if t.first_depth_mm is not None
                else f"{t.circles} circles")
            res = f", residual {t.residual_mm:.3f} mm" if t.residual_mm is not None else ""
            print(f"  touch {t.index}: {state}{res}")
        print(f"\nwrote {args.out}")
    if args.json:
        write_json(args.json, result)
    return 0
