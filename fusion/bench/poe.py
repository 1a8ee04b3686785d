"""``vtloc bench poe``: POE spread against the window of hand travel, paper's method vs improved.

Seeded open-loop descents of the ``paper`` scenario (1 m approach, wrist play, sensor noise): one camera's
frames from the start down to ``--to-waypoint`` (75: the hand 25 cm above the goal) are cut into
non-overlapping windows of 1, 5, 7.5, 10, 15 and 20 cm of travel. Per window:

- paper: Algorithm 1 on the pair of frames that spans the window (``--paper-pairs span``, the default), or
  on every consecutive pair, averaged over the window (``consecutive``). Consecutive pairs are 3 mm apart,
  where the play's rotation pushes most POEs off the image and their mean stops shrinking with the window;
  across the window, the rotation's pull on the POE falls as 1/baseline, which is the paper's trend;
- improved: the line through the chained, derotated frames' play pivots (``frontends.poe.windows.improved_line``
  with the estimator config's ``play_pivot_hand_m``): the hand's path, so the POE predicts the contact
  point, which the paper's table measures. Each frame's measured rotation says how far the play moved
  its camera about the wrist; without that (``improved_camera``, opt-in: the line through the camera
  centres) the 1 cm windows spread by the cameras' true jitter, ~34 px at 0.25° play.

Figures per window length and method:
- ``std_px`` [x, y]: the spread of the window POEs about each descent's mean, pooled over descents, which
  is what the paper's table reports (it had no ground truth);
- ``error_std_px`` [x, y]: the std of the error against the true heading of the window (the line
  through the true camera centres, or the true pivots for ``improved``, in the true first frame). The
  wrist play moves the cameras by a fraction of a millimetre per frame, so at short windows the camera's
  true heading itself spreads;
- ``valid_fraction``: windows with a valid estimate.
"""

from __future__ import annotations

import argparse
import logging
import sys
from itertools import pairwise

import numpy as np

log = logging.getLogger(__name__)

WINDOWS_CM = (1.0, 5.0, 7.5, 10.0, 15.0, 20.0)
PAPER_STD_PX = {1.0: (284, 98), 5.0: (146, 60), 7.5: (62, 55), 10.0: (19, 27), 15.0: (21, 20), 20.0: (17, 15)}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="paper", help="scenario name or YAML path (default: paper)")
    parser.add_argument("--world", choices=("sim", "planar"), default="sim",
                        help="sim: the full synthetic world; planar: the exact textured-plane stand-in")
    parser.add_argument("--object", default=None, help="object for the sim world (default: the scenario's)")
    parser.add_argument("--camera", default="rgbd", help="rig camera to use (default: rgbd)")
    parser.add_argument("--trials", type=int, default=2, help="seeded descents (default 2; --full: 8)")
    parser.add_argument("--full", action="store_true", help="the full protocol: 8 descents")
    parser.add_argument("--to-waypoint", type=int, default=75, help="last waypoint of the descent (default 75)")
    parser.add_argument("--play-deg", type=float, default=None, help="override the scenario's play_deg")
    parser.add_argument("--methods", default="paper,improved",
                        help="comma list of paper,improved,improved_camera (the improved line through the "
                             "camera centres instead of the hand's pivots)")
    parser.add_argument("--paper-pairs", choices=("consecutive", "span"), default="span",
                        help="paper: Algorithm 1 once on the pair that spans the window (its first and last "
                             "frames; the default, as the paper's servo reads its window), or on every "
                             "consecutive pair, averaged over the window")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="write the figures as JSON to PATH ('-' = stdout)")


def make_world(args, seed: int, scenario, rig):
    """A world for one descent with a seeded goal error."""
    if args.world == "planar":
        from vtloc.sim.standins.planar_world import PlanarServoWorld

        rng = np.random.default_rng(seed)
        target = np.array([scenario.placement.x_m, scenario.placement.y_m, scenario.table.z_m])
        err = rng.uniform(-scenario.goal_error.random_max_m, scenario.goal_error.random_max_m, 2)
        world = PlanarServoWorld(scenario, rig, target, err, seed=seed, cameras=(args.camera,))
        world.tracking = True
        return world
    import dataclasses

    from vtloc.sim.world.world import SimWorld

    # render only what is used; the rig refuses uncertainty entries for cameras it no longer has
    unc = rig.calibration_uncertainty
    kept = {k: v for k, v in unc.cameras.items() if k == args.camera}
    one_camera = dataclasses.replace(rig, cameras=[rig.camera(args.camera)],
                                     calibration_uncertainty=dataclasses.replace(unc, cameras=kept))
    return SimWorld(scenario, one_camera, args.object or scenario.object, seed=seed)


def descent_frames(world, camera: str, to_waypoint: int):
    """(frame, FK world_T_hand, true world_T_hand) for every frame of ``camera`` on the way down."""
    from vtloc.frontends.core.records import CameraFrame, GroundTruth, RobotState

    out, fk, truth = [], None, {}
    for rec in world.advance(to_waypoint):
        if isinstance(rec, RobotState):
            fk = rec.world_T_hand
        elif isinstance(rec, GroundTruth):
            truth[rec.stamp_ns] = rec.world_T_hand
        elif isinstance(rec, CameraFrame) and rec.camera_id == camera and fk is not None:
            out.append((rec, fk, truth.get(rec.stamp_ns)))
    return out


def true_line_poe(K, true_cams: list[np.ndarray], point_cam=None) -> np.ndarray:
    """The heading of a window: the line through the true camera centres (or through ``point_cam``, a
    point fixed in the camera frame, metres), seen in the true first frame."""
    R0, c0 = true_cams[0][:3, :3], true_cams[0][:3, 3]
    q = np.zeros(3) if point_cam is None else np.asarray(point_cam, dtype=np.float64)
    C = np.array([R0.T @ (T[:3, :3] @ q + T[:3, 3] - c0) for T in true_cams])
    direction = np.linalg.svd(C - C.mean(axis=0), full_matrices=False)[2][0]
    p = K @ direction
    return p[:2] / p[2]


def run_descent(args, seed, scenario, rig, methods, windows_cm):
    """Per window length and method: lists of (estimate px or None, truth px), for one descent."""
    from vtloc.frontends.core.poses import inverse
    from vtloc.frontends.poe.paper import PaperPOEConfig, estimate_poe_paper
    from vtloc.frontends.poe.windows import WindowFrame, average_headings, improved_line, split_windows
    from vtloc.fusion.estimator.config import load_estimator_config

    cam = rig.camera(args.camera)
    world = make_world(args, seed, scenario, rig)
    try:
        frames = descent_frames(world, cam.name, args.to_waypoint)
    finally:
        if hasattr(world, "close"):
            world.close()
    hand_T_cam = cam.hand_T_cam.matrix()
    # vtloc's pivot is its configured one; the truth's is the scenario's (the sim's wrist centre)
    pivot_cam = (inverse(hand_T_cam) @ np.r_[load_estimator_config().play_pivot_hand_m, 1.0])[:3]
    true_pivot_cam = (inverse(hand_T_cam) @ np.r_[0.0, 0.0, -scenario.play.lever_m, 1.0])[:3]
    fk_cams = [fk @ hand_T_cam for _, fk, _ in frames]
    true_cams = [t @ hand_T_cam for _, _, t in frames]
    start = fk_cams[0][:3, 3]
    travel = [float(np.linalg.norm(T[:3, 3] - start)) for T in fk_cams]
    table_z = scenario.table.z_m
    paper_pairs = None
    span = args.paper_pairs == "span"
    cfg = PaperPOEConfig(seed=seed)
    if "paper" in methods and not span:
        paper_pairs = [estimate_poe_paper(f0.rgb, f1.rgb, stamp0_ns=f0.stamp_ns, stamp1_ns=f1.stamp_ns,
                                          camera_id=cam.name, config=cfg)
                       for (f0, _, _), (f1, _, _) in pairwise(frames)]
    results = {(w, m): [] for w in windows_cm for m in methods}
    for w_cm in windows_cm:
        for a, b in split_windows(travel, w_cm / 100.0):
            truth = true_line_poe(cam.K, true_cams[a:b + 1])
            if "paper" in methods:
                if span:
                    (f0, _, _), (f1, _, _) = frames[a], frames[b]
                    h = estimate_poe_paper(f0.rgb, f1.rgb, stamp0_ns=f0.stamp_ns, stamp1_ns=f1.stamp_ns,
                                           camera_id=cam.name, config=cfg)
                else:
                    h = average_headings(paper_pairs[a:b], "paper")
                results[(w_cm, "paper")].append((h.poe_px if h.valid else None, truth))
            improved = [m for m in methods if m in ("improved", "improved_camera")]
            if improved:
                n = b - a
                stride = max(1, round(n / 10))          # about ten registrations per window
                wf = [WindowFrame(f.rgb, f.stamp_ns, travel[i], float(fk_cams[i][2, 3] - table_z),
                                  fk_cams[i][:3, :3].T @ np.array([0.0, 0.0, 1.0]))
                      for i, (f, _, _) in enumerate(frames[a:b + 1], start=a)]
            for m in improved:
                hand = m == "improved"
                h = improved_line(wf, cam.K, cam.name, dist_coeffs=cam.dist_coeffs, stride=stride,
                                  pivot_cam_m=pivot_cam if hand else None).heading
                true_heading = true_line_poe(cam.K, true_cams[a:b + 1], true_pivot_cam) if hand else truth
                results[(w_cm, m)].append((h.poe_px if h.valid else None, true_heading))
    return results


def summarize(per_descent: list[dict], windows_cm, methods) -> list[dict]:
    rows = []
    for w_cm in windows_cm:
        for m in methods:
            spreads, errors, n_valid, n_all = [], [], 0, 0
            for res in per_descent:
                items = res[(w_cm, m)]
                n_all += len(items)
                est = np.array([e for e, _ in items if e is not None])
                tru = np.array([t for e, t in items if e is not None])
                n_valid += len(est)
                if len(est) >= 2:
                    spreads.append(est - est.mean(axis=0))
                if len(est):
                    errors.append(est - tru)
            dev = np.concatenate(spreads) if spreads else np.zeros((0, 2))
            dof = max(len(dev) - len(spreads), 1)
            std = np.sqrt((dev**2).sum(axis=0) / dof) if len(dev) else np.full(2, np.nan)
            err = np.concatenate(errors) if errors else np.zeros((0, 2))
            err_std = err.std(axis=0, ddof=1) if len(err) > 1 else np.full(2, np.nan)
            rows.append({"window_cm": w_cm, "method": m, "std_px": std.round(2).tolist(),
                         "error_std_px": err_std.round(2).tolist(),
                         "valid_fraction": round(n_valid / n_all, 3) if n_all else 0.0,
                         "windows": n_all, "paper_std_px": list(PAPER_STD_PX[w_cm])})
    return rows


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from tqdm import tqdm

    from vtloc.frontends.core.rig import load_rig
    from vtloc.fusion.eval.report import markdown_table, write_json
    from vtloc.sim.world.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    if args.play_deg is not None:
        scenario = scenario.with_overrides(play=dataclasses.replace(scenario.play, play_deg=args.play_deg))
    rig = load_rig()
    methods = [m for m in args.methods.split(",") if m]
    if not methods or not set(methods) <= {"paper", "improved", "improved_camera"}:
        print(f"vtloc bench poe: --methods must be from paper,improved,improved_camera, got {args.methods}",
              file=sys.stderr)
        return 2
    trials = 8 if args.full else args.trials
    per_descent = [run_descent(args, args.seed + i, scenario, rig, methods, WINDOWS_CM)
                   for i in tqdm(range(trials), desc="descents", file=sys.stderr, disable=None)]
    rows = summarize(per_descent, WINDOWS_CM, methods)
    table = [[r["window_cm"], r["method"], r["std_px"], r["error_std_px"], r["valid_fraction"], r["windows"],
              r["paper_std_px"]] for r in rows]
    print(f"POE std vs window ({args.world} world, scenario {scenario.name}, play {scenario.play.play_deg}°, "
          f"camera {args.camera}, {trials} descents)\n")
    print(markdown_table(["window cm", "method", "std px [x, y]", "error std px [x, y]", "valid", "windows",
                          "paper std px"], table))
    if args.json:
        write_json(args.json, {"bench": "poe", "world": args.world, "scenario": scenario.name,
                               "play_deg": scenario.play.play_deg, "camera": args.camera, "trials": trials,
                               "rows": rows})
    return 0
