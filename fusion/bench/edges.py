"""``vtloc bench edges``: edge-based object pose, the paper's method against the improved one.

Seeded trials on the six procedural objects: the RGB-D camera looks down at the table from 20–40 cm,
tilted up to 10°, at the object placed with a random yaw and offset. The image is a shaded white render on
black with sensor noise; the depth, where the camera has one (beyond its minimum range), is the rendered
depth with noise. Both forms start from the coarse step; the table normal in the camera frame (from
kinematics) is known up to a wrist-play error (0.3° per axis); the improved form uses it as a soft prior
with σ = 0.5° (``up_sigma_deg``). Errors are taken modulo the object's symmetry (``ObjectModel.symmetry``),
about the mesh's bounding-box centre, the raw rotation error beside. The camera renders the visual mesh;
the edge model samples the edge mesh (a scan's simplified one).

JSON per method: median_lateral_mm, median_depth_mm, median_rot_deg, success_rate (< 5 mm and < 3°),
median_ms (wall clock), median_cpu_ms (process CPU time: on a machine shared with other jobs the wall
clock overstates the solve), nees_median (6-DoF NEES; ≈ 6 when the covariance is consistent), plus the
per-solve times (``solve_ms``, ``solve_cpu_ms``) so ``bench speed`` can form ratios. The solve time
starts from the edge image (edge detection, common to both forms, is not in it).
"""

from __future__ import annotations

import argparse
import logging
import sys
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)

OBJECTS = ("box_cutter", "folding_knife", "glue_gun", "circuit_board", "metal_pin", "m6_bolt")
SUCCESS_MM = 5.0
SUCCESS_DEG = 3.0


@dataclass
class EdgeTrial:
    rgb: np.ndarray
    depth_m: np.ndarray | None
    cam_T_obj: np.ndarray
    up_cam: np.ndarray           # table normal in the camera frame as kinematics reports it
    range_m: float


def make_trial(mesh, camera, rng: np.random.Generator, range_m: float, tilt_max_deg: float = 10.0,
               play_deg: float = 0.3, noise_sigma: float = 2.0) -> EdgeTrial:
    """One synthetic view of ``mesh`` (resting on the table, z up) through ``camera`` (a CameraConfig)."""
    from scipy.spatial.transform import Rotation

    from vtloc.frontends.core.poses import inverse, look_at, make_pose
    from vtloc.frontends.edges.render import shaded_view

    yaw = rng.uniform(-np.pi, np.pi)
    world_T_obj = make_pose(Rotation.from_rotvec([0, 0, yaw]).as_matrix(), [0.0, 0.0, 0.0])
    tilt = np.radians(rng.uniform(0.0, tilt_max_deg))
    azimuth = rng.uniform(-np.pi, np.pi)
    look_dir = np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), -np.cos(tilt)])
    target = np.array([*rng.uniform(-0.02, 0.02, 2), 0.0])
    eye = target - range_m * look_dir
    world_T_cam = look_at(eye, target, up=(0.0, 1.0, 0.0))
    cam_T_obj = inverse(world_T_cam) @ world_T_obj
    rgb, depth = shaded_view(mesh, cam_T_obj, camera.K, camera.width, camera.height)
    noisy = np.clip(rgb.astype(np.float64) + rng.normal(0.0, noise_sigma, rgb.shape), 0, 255).astype(np.uint8)
    depth_m = None
    if camera.has_depth:
        depth_m = np.where(depth > 0, depth + rng.normal(0.0, camera.depth_noise_m, depth.shape), np.nan)
        depth_m[depth_m < camera.depth_min_range_m] = np.nan
    play = Rotation.from_rotvec(rng.normal(0.0, np.radians(play_deg), 3)).as_matrix()
    up_cam = play @ (world_T_cam[:3, :3].T @ np.array([0.0, 0.0, 1.0]))
    return EdgeTrial(noisy, depth_m, cam_T_obj, up_cam, range_m)


def pose_errors(cam_T_est: np.ndarray, cam_T_true: np.ndarray, cov: np.ndarray | None,
                symmetry="none", centre_obj=(0.0, 0.0, 0.0)) -> dict:
    """Lateral / depth (camera frame, m), rotation (rad) errors and the NEES, modulo the symmetry (the
    object's ``SymmetryGroup``, or a name taken about ``centre_obj``: a pin lying on the table has its axis
    above the obj origin, which sits on the table), with the raw rotation error beside (``rot_rad_raw``)."""
    import gtsam

    from vtloc.frontends.objects.symmetry import SymmetryGroup

    group = symmetry if isinstance(symmetry, SymmetryGroup) else SymmetryGroup.from_name(symmetry, centre_obj)
    truth = group.equivalent(cam_T_true, cam_T_est)
    dt = cam_T_est[:3, 3] - truth[:3, 3]
    xi = gtsam.Pose3.Logmap(gtsam.Pose3(truth).between(gtsam.Pose3(cam_T_est)))
    raw = gtsam.Pose3.Logmap(gtsam.Pose3(np.asarray(cam_T_true, float)).between(gtsam.Pose3(cam_T_est)))
    out = {"lateral_m": float(np.linalg.norm(dt[:2])), "depth_m": float(abs(dt[2])),
           "rot_rad": float(np.linalg.norm(xi[:3])), "rot_rad_raw": float(np.linalg.norm(raw[:3])),
           "nees": float("nan")}
    if cov is not None and np.all(np.isfinite(cov)):
        if group.continuous_axis is not None:
            # The rotation about the symmetry axis is unobservable and was chosen to fit; drop it.
            axis = np.zeros(6)
            axis[group.continuous_axis] = 1.0
            P = np.eye(6) - np.outer(axis, axis)
            info = P @ np.linalg.pinv(P @ cov @ P, rcond=1e-12) @ P
            out["nees"] = float(xi @ info @ xi)
        else:
            out["nees"] = float(xi @ np.linalg.solve(cov, xi))
    return out


def run_bench(objects=OBJECTS, trials_per_object: int = 5, seed: int = 0, methods=("improved", "paper"),
              range_m=(0.20, 0.40), progress: bool = True, up_sigma_deg: float | None = 0.5) -> dict:
    """Run the seeded trials; returns {"methods": {name: summary}, "trials": [...]}."""
    from tqdm import tqdm

    from vtloc.frontends.core.rig import load_rig
    from vtloc.frontends.edges import improved as edges_improved
    from vtloc.frontends.edges import paper as edges_paper
    from vtloc.frontends.edges.images import color_edges
    from vtloc.frontends.edges.model import EdgeModel
    from vtloc.frontends.objects.library import load_object

    camera = load_rig().camera("rgbd")
    rng = np.random.default_rng(seed)
    rows = []
    jobs = [(name, k) for name in objects for k in range(trials_per_object)]
    models = {}
    for name, k in tqdm(jobs, desc="bench edges", disable=None if progress else True, file=sys.stderr):
        if name not in models:
            obj = load_object(name, relief=False)
            models[name] = (EdgeModel(obj.edge_model_mesh), obj.symmetry, obj.visual_mesh)
        model, symmetry, visual = models[name]
        trial = make_trial(visual, camera, rng, float(rng.uniform(*range_m)))
        # Colour edges in every trial: the comparison is of the solvers on the same edges.
        edges = color_edges(trial.rgb, expected_shape=(camera.height, camera.width))
        for method in methods:
            if method == "improved":
                res = edges_improved.solve(edges, camera.K, model, depth_m=trial.depth_m, up_cam=trial.up_cam,
                                           up_sigma_rad=np.radians(up_sigma_deg) if up_sigma_deg else None)
            else:   # "paper_curvature": the paper's pose with the honest covariance it carries as a factor
                settings = edges_paper.PaperSettings(covariance="curvature" if method == "paper_curvature" else "fixed")
                res = edges_paper.solve(edges, camera.K, model, depth_m=trial.depth_m, up_cam=trial.up_cam,
                                        settings=settings)
            row = {"object": name, "trial": k, "method": method, "range_m": trial.range_m,
                   "solve_ms": res.solve_ms, "solve_cpu_ms": res.solve_cpu_ms, "converged": res.pose.converged,
                   "reason": res.pose.reason,
                   "renders": res.renders}
            if res.pose.converged:
                row.update(pose_errors(res.pose.cam_T_obj, trial.cam_T_obj, res.pose.cov, symmetry))
            rows.append(row)
    return {"methods": {m: summarize([r for r in rows if r["method"] == m]) for m in methods},
            "trials": rows, "seed": seed, "trials_per_object": trials_per_object,
            "objects": list(objects), "range_m": list(range_m)}


def summarize(rows: list[dict]) -> dict:
    """Medians over converged trials; success counts every trial (a failure is not a success)."""
    ok = [r for r in rows if r["converged"]]

    def med(key, scale=1.0):
        vals = [r[key] * scale for r in ok if np.isfinite(r.get(key, np.nan))]
        return float(np.median(vals)) if vals else float("nan")

    success = [r["converged"] and np.hypot(r["lateral_m"], r["depth_m"]) * 1e3 < SUCCESS_MM
               and np.degrees(r["rot_rad"]) < SUCCESS_DEG for r in rows]
    return {
        "trials": len(rows),
        "converged_rate": len(ok) / max(1, len(rows)),
        "median_lateral_mm": med("lateral_m", 1e3),
        "median_depth_mm": med("depth_m", 1e3),
        "median_rot_deg": med("rot_rad", 180.0 / np.pi),
        "success_rate": float(np.mean(success)) if rows else float("nan"),
        "median_ms": float(np.median([r["solve_ms"] for r in rows])) if rows else float("nan"),
        "median_cpu_ms": float(np.median([r.get("solve_cpu_ms", np.nan) for r in rows])) if rows else float("nan"),
        "nees_median": med("nees"),
        "solve_ms": [r["solve_ms"] for r in rows],
        "solve_cpu_ms": [r.get("solve_cpu_ms", float("nan")) for r in rows],
    }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", metavar="PATH", help="write the results as JSON (- for stdout)")
    parser.add_argument("--trials", type=int, default=5, help="trials per object (default 5)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--objects", nargs="+", default=list(OBJECTS),
                        help="objects or sets (ycb:dev); default: the six procedural objects")
    parser.add_argument("--methods", nargs="+", default=["improved", "paper"],
                        choices=["improved", "paper", "paper_curvature"],
                        help="paper_curvature: the paper's pose with the curvature covariance it has as a factor")


def run(args: argparse.Namespace) -> int:
    from vtloc.frontends.objects.library import expand_objects
    from vtloc.fusion.eval.report import markdown_table, write_json

    args.objects = expand_objects(args.objects)
    result = run_bench(tuple(args.objects), args.trials, args.seed, tuple(args.methods))
    headers = ["method", "trials", "lateral mm", "depth mm", "rot °", "success", "median ms", "median CPU ms",
               "NEES median"]
    rows = [[m, s["trials"], s["median_lateral_mm"], s["median_depth_mm"], s["median_rot_deg"],
             s["success_rate"], s["median_ms"], s["median_cpu_ms"], s["nees_median"]]
            for m, s in result["methods"].items()]
    print(markdown_table(headers, rows))
    per_object = []
    for m in args.methods:
        for name in args.objects:
            sub = summarize([r for r in result["trials"] if r["method"] == m and r["object"] == name])
            per_object.append([m, name, sub["median_lateral_mm"], sub["median_depth_mm"], sub["median_rot_deg"],
                               sub["success_rate"], sub["median_ms"], sub["nees_median"]])
    print()
    print(markdown_table(["method", "object", "lateral mm", "depth mm", "rot °", "success", "median ms",
                          "NEES median"], per_object))
    if args.json:
        write_json(args.json, result)
    return 0
