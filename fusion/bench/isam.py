"""``vtloc bench isam``: the estimator's per-keyframe iSAM2 cost on synthetic measurements.

A straight descent with one keyframe per robot state, two camera-pose factors and two heading factors per
keyframe (the cameras stop measuring poses inside their minimum range), and a textured touch at the end.
For each size it reports the iSAM2 update time per keyframe (median, p95, and the median over the last
100 keyframes to show whether the cost stays flat), the touch's gating and relinearization time, and the
agreement of the final online estimate with batch LM on the same factors.

JSON per size: keyframes, median_update_ms, p95_update_ms, last100_median_update_ms, the same three as process
CPU time (``*_cpu_ms``, robust to a busy machine), median_estimate_ms (marginal covariance after each update),
touch_ms, batch_s, online_vs_batch_mm, online_vs_batch_deg, error_mm, error_deg (fused final against truth).
"""

from __future__ import annotations

import argparse
import sys
import time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--keyframes", type=int, nargs="+", default=[100, 1000],
                        help="graph sizes to time (default: 100 1000)")
    parser.add_argument("--spacing-m", type=float, default=None,
                        help="keyframe spacing (m); default: every size spans the same 1 m descent. With a "
                             "spacing, longer graphs get longer descents, so each keyframe carries the same factors")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", metavar="PATH", help="write the figures as JSON (- for stdout)")


def run_size(n_keyframes: int, seed: int, spacing_m: float | None = None) -> dict:
    from dataclasses import replace

    import numpy as np

    from vtloc.frontends.core.poses import pose_distance_m_rad
    from vtloc.frontends.core.rig import load_rig
    from vtloc.fusion.estimator.config import load_estimator_config
    from vtloc.fusion.estimator.estimator import Estimator
    from vtloc.sim.standins.measurements import feed, make_descent

    rig = load_rig()
    height = 1.0 if spacing_m is None else spacing_m * (n_keyframes - 1)
    sc = make_descent(rig, n_states=n_keyframes, start_height_m=height, seed=seed)
    step = np.linalg.norm(sc.robot_states[1].world_T_hand[:3, 3] - sc.robot_states[0].world_T_hand[:3, 3])
    cfg = replace(load_estimator_config(), keyframe_travel_m=0.5 * step,  # every state is a keyframe
                  heading_min_baseline_m=0.5 * step)
    est = Estimator(rig, cfg, mode="fused")
    feed(est, sc, touch=False)
    t0 = time.perf_counter()
    est.add_tactile(sc.touch)
    online = est.update()
    touch_ms = 1e3 * (time.perf_counter() - t0)
    ms = np.asarray(est.update_times_ms[:-1])
    cpu = np.asarray(est.update_cpu_times_ms[:-1])
    t0 = time.perf_counter()
    offline = est.batch()
    batch_s = time.perf_counter() - t0
    d_t, d_r = pose_distance_m_rad(online.world_T_obj, offline.world_T_obj)
    e_t, e_r = pose_distance_m_rad(sc.world_T_obj, online.world_T_obj)
    return {
        "keyframes": online.diagnostics["keyframes"],
        "median_update_ms": float(np.median(ms)),
        "p95_update_ms": float(np.percentile(ms, 95)),
        "last100_median_update_ms": float(np.median(ms[-100:])),
        "median_update_cpu_ms": float(np.median(cpu)),
        "p95_update_cpu_ms": float(np.percentile(cpu, 95)),
        "last100_median_update_cpu_ms": float(np.median(cpu[-100:])),
        "median_estimate_ms": online.diagnostics["timings"]["median_estimate_ms"],
        "touch_ms": touch_ms,
        "batch_s": batch_s,
        "online_vs_batch_mm": 1e3 * d_t,
        "online_vs_batch_deg": float(np.degrees(d_r)),
        "error_mm": 1e3 * e_t,
        "error_deg": float(np.degrees(e_r)),
        "touch_accepted": bool(online.diagnostics["gating"][-1]["accepted"]),
        "factors": online.diagnostics["factors"],
    }


def run(args: argparse.Namespace) -> int:
    from vtloc.fusion.eval.report import markdown_table, write_json

    results = [run_size(n, args.seed, args.spacing_m) for n in args.keyframes]
    headers = ["keyframes", "update median ms", "p95 ms", "last-100 median ms", "CPU median ms", "CPU p95 ms",
               "CPU last-100 ms", "marginal ms", "touch ms", "batch s", "online−batch mm", "online−batch °",
               "error mm", "error °"]
    rows = [[r["keyframes"], r["median_update_ms"], r["p95_update_ms"], r["last100_median_update_ms"],
             r["median_update_cpu_ms"], r["p95_update_cpu_ms"], r["last100_median_update_cpu_ms"],
             r["median_estimate_ms"], r["touch_ms"], r["batch_s"], r["online_vs_batch_mm"],
             r["online_vs_batch_deg"], r["error_mm"], r["error_deg"]] for r in results]
    print(markdown_table(headers, rows))
    if args.json:
        write_json(args.json, {"sizes": results})
    sys.stdout.flush()
    return 0
