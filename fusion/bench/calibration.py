"""``vtloc bench calibration``: the rig's calibration against the truth, over seeded sim sessions.

Each seed records a ``handeye`` session (a real cell's errors: the mounts, intrinsics, latencies and
jitter, the arm's kinematic error, the wrist's play, lighting, clutter; see ``configs/scenarios/
handeye.yaml``) and runs the calibrations in the README's order, as a user would: the hand-eye of every
camera (with OpenCV's closed forms compared), the stream latencies, then the gel mount with the rig the
first two produced. Every figure is scored against the log's truth: per camera the hand-eye error (mm,
deg) and each closed form's; per stream the latency error (ms); the gel mount's error; and the errors
divided by their σ (z), whose spread (RMS over seeds and components) says whether the σ is honest.

A session takes about 15 minutes to simulate on two cores; ``--keep DIR`` keeps the logs and reuses
them on the next run. The seeds are a sweep (``--workers N`` on a local Ray, ``--ray ADDRESS``,
``--resume``): each seed records and scores its own session, and the figures are the same whatever N.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import time
from pathlib import Path

import numpy as np

from vtloc.fusion.sweep.options import add_sweep_arguments

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seeds", type=int, default=5, help="sessions (seeds 0..N-1, default 5)")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--scenario", default="handeye", help="a calibration scenario (default handeye)")
    parser.add_argument("--views", type=int, default=None, help="board views per session (default: the scenario's)")
    parser.add_argument("--touches", type=int, default=None, help="touches per session (default: the scenario's)")
    parser.add_argument("--keep", type=Path, default=None, metavar="DIR", help="keep (and reuse) the logs here")
    parser.add_argument("--json", default=None, help="write the figures as JSON to PATH ('-' = stdout)")
    add_sweep_arguments(parser, "seeds")


def _error(truth: np.ndarray, est: np.ndarray) -> np.ndarray:
    """[ω, v] of truth⁻¹·estimate (rad, m): the estimate's error in its own frame, as its covariance is."""
    from vtloc.frontends.core.poses import inverse, matrix_to_rotvec

    E = inverse(truth) @ est
    return np.r_[matrix_to_rotvec(E[:3, :3]), E[:3, 3]]


def _pose_error(truth: np.ndarray, est: np.ndarray) -> tuple[float, float]:
    from vtloc.frontends.core.poses import pose_distance_m_rad

    dt, da = pose_distance_m_rad(truth, est)
    return 1e3 * dt, math.degrees(da)


def run_session(log_path: Path) -> dict:
    """The three calibrations on one log, scored against its truth."""
    from vtloc.frontends.core.charuco import BoardSpec
    from vtloc.frontends.objects.mesh_io import load_mesh
    from vtloc.fusion.calibrate.board import BoardDetector
    from vtloc.fusion.calibrate.gel_mount import calibrate_gel_mount
    from vtloc.fusion.calibrate.latencies import latencies_from_session
    from vtloc.fusion.calibrate.rig_out import with_hand_eye, with_latencies
    from vtloc.fusion.calibrate.session import read_board_session
    from vtloc.fusion.log.reader import LogReader

    with LogReader(log_path) as reader:
        rig, sim = reader.rig, reader.metadata["sim"]
    truth = json.loads(sim["cell_truth"])
    spec = BoardSpec.parse(sim["calibration_board"])
    detector = BoardDetector(spec)
    cameras = [c.name for c in rig.cameras]
    t0 = time.perf_counter()
    session = read_board_session(log_path, detector, cameras)
    lat = latencies_from_session(session, detector, rig, cameras)
    he = lat.hand_eye
    out: dict = {"log": str(log_path), "cameras": {}, "latency": {}}
    for name, c in he.cameras.items():
        T = np.asarray(truth["cameras"][name]["hand_T_cam_true"])
        mm, deg = _pose_error(T, c.hand_T_cam)
        z = _error(T, c.hand_T_cam) / np.sqrt(np.diag(c.cov))
        forms = {f.method: _pose_error(T, f.hand_T_cam) for f in c.closed_forms if f.hand_T_cam is not None}
        K_true = np.array([truth["cameras"][name][k] for k in ("fx_true", "fy_true", "cx_true", "cy_true")])
        out["cameras"][name] = {"mm": mm, "deg": deg, "z": z.tolist(), "views": c.used_views,
                                "sigma_mm": c.sigma_mm.tolist(), "sigma_deg": c.sigma_deg.tolist(),
                                "closed_forms": forms, "start": c.closed_forms[0].method,
                                "K_error": (c.K - K_true).tolist(), "K_z": ((c.K - K_true) / c.K_sigma).tolist()}
    for name, e in lat.estimates.items():
        true_ms = truth["gelsight"]["latency_ms"] if name == "gelsight" else truth["cameras"][name]["latency_ms"]
        out["latency"][name] = {"error_ms": e.latency_ms - true_ms, "sigma_ms": e.sigma_ms,
                                "z": (e.latency_ms - true_ms) / e.sigma_ms}
    calibrated = with_latencies(with_hand_eye(rig, he), lat.estimates)
    mesh = load_mesh(Path(log_path).with_suffix(".object.stl"))
    gm = calibrate_gel_mount(log_path, mesh, np.asarray(json.loads(sim["board_T_obj"])), calibrated, spec)
    G = np.asarray(truth["gelsight"]["hand_T_gel_true"])
    mm, deg = _pose_error(G, gm.hand_T_gel)
    out["gel_mount"] = {"mm": mm, "deg": deg, "z": (_error(G, gm.hand_T_gel) / np.sqrt(np.diag(gm.cov))).tolist(),
                        "touches": sum(t.residual_mm is not None for t in gm.touches),
                        "sigma_mm": gm.sigma_mm.tolist(), "sigma_deg": gm.sigma_deg.tolist()}
    out["calibration_s"] = time.perf_counter() - t0
    return out


def calibration_trial(scenario: str, seed: int, folder: str, overrides: dict | None) -> dict:
    """One seed: its session recorded into ``folder`` (reused when it is there already) and scored."""
    from vtloc.fusion.session.sim import record_sim_run

    path = Path(folder) / f"{scenario}_{seed}.mcap"
    if not (path.exists() and path.with_suffix(".object.stl").exists()):
        t0 = time.perf_counter()
        record_sim_run(path, scenario=scenario, seed=seed, scenario_overrides=overrides or None, progress=False)
        log.info("seed %d: session recorded in %.0f s", seed, time.perf_counter() - t0)
    s = run_session(path)
    s["seed"] = seed
    log.info("seed %d: %s", seed, {c: (round(v["mm"], 3), round(v["deg"], 4)) for c, v in s["cameras"].items()})
    return s


def _spread(z: list[float]) -> float:
    """RMS of z-scores: 1 for an honest σ."""
    return float(np.sqrt(np.mean(np.square(z)))) if z else float("nan")


def summarize(sessions: list[dict]) -> dict:
    cams = sorted({c for s in sessions for c in s["cameras"]})
    out: dict = {"sessions": len(sessions), "cameras": {}, "latency": {}, "gel_mount": {}}
    for c in cams:
        rows = [s["cameras"][c] for s in sessions]
        methods = sorted({m for r in rows for m in r["closed_forms"]})
        out["cameras"][c] = {
            "worst_mm": max(r["mm"] for r in rows), "worst_deg": max(r["deg"] for r in rows),
            "median_mm": float(np.median([r["mm"] for r in rows])),
            "median_deg": float(np.median([r["deg"] for r in rows])),
            "z_spread_rot": _spread([v for r in rows for v in r["z"][:3]]),
            "z_spread_trans": _spread([v for r in rows for v in r["z"][3:]]),
            "closed_forms_worst": {m: (max(r["closed_forms"][m][0] for r in rows if m in r["closed_forms"]),
                                       max(r["closed_forms"][m][1] for r in rows if m in r["closed_forms"]))
                                   for m in methods}}
    for name in sorted({n for s in sessions for n in s["latency"]}):
        rows = [s["latency"][name] for s in sessions if name in s["latency"]]
        out["latency"][name] = {"worst_abs_ms": max(abs(r["error_ms"]) for r in rows),
                                "z_spread": _spread([r["z"] for r in rows])}
    rows = [s["gel_mount"] for s in sessions]
    out["gel_mount"] = {"worst_mm": max(r["mm"] for r in rows), "worst_deg": max(r["deg"] for r in rows),
                        "z_spread_rot": _spread([v for r in rows for v in r["z"][:3]]),
                        "z_spread_trans": _spread([v for r in rows for v in r["z"][3:]])}
    return out


def run(args: argparse.Namespace) -> int:
    import tempfile

    from vtloc.fusion.eval.report import markdown_table
    from vtloc.fusion.sweep.document import write_document
    from vtloc.fusion.sweep.engine import Trial, final_document
    from vtloc.fusion.sweep.options import sweep_from_args

    folder = args.keep or Path(tempfile.mkdtemp(prefix="vtloc_bench_calibration_"))
    folder.mkdir(parents=True, exist_ok=True)
    overrides = {}
    if args.views is not None:
        overrides["calibration__views__count"] = args.views
    if args.touches is not None:
        overrides["calibration__touches__count"] = args.touches
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    common = {"scenario": args.scenario, "folder": str(folder.resolve()), "overrides": overrides or None}
    trials = [Trial(f"seed{seed}", calibration_trial, {**common, "seed": seed}, seed) for seed in seeds]
    plan_args = {"bench": "calibration", "scenario": args.scenario, "seeds": list(seeds), "overrides": overrides}
    result = sweep_from_args(args, trials, plan_args, desc="calibration sessions")
    sessions = [o.result for o in result.outcomes if o.ok]
    if not sessions:
        print("\n".join([*result.failure_lines(), "vtloc bench calibration: no session could be scored"]))
        return 1
    summary = summarize(sessions)
    if args.json != "-":
        rows = []
        for s in sessions:
            for c, v in s["cameras"].items():
                rows.append([s["seed"], f"hand-eye {c}", f"{v['mm']:.3f} mm", f"{v['deg']:.4f}°",
                             f"start: {v['start']}, {v['views']} views"])
            for n, v in s["latency"].items():
                rows.append([s["seed"], f"latency {n}", f"{v['error_ms']:+.2f} ms", f"σ {v['sigma_ms']:.2f} ms", ""])
            g = s["gel_mount"]
            rows.append([s["seed"], "gel mount", f"{g['mm']:.3f} mm", f"{g['deg']:.4f}°", f"{g['touches']} touches"])
        print(markdown_table(["seed", "calibration", "error", "error / σ", "notes"], rows))
        worst = []
        for c, v in summary["cameras"].items():
            worst.append([f"hand-eye {c}", f"{v['worst_mm']:.3f} mm, {v['worst_deg']:.4f}°",
                          f"{v['z_spread_trans']:.2f} / {v['z_spread_rot']:.2f}"])
        for n, v in summary["latency"].items():
            worst.append([f"latency {n}", f"{v['worst_abs_ms']:.2f} ms", f"{v['z_spread']:.2f}"])
        g = summary["gel_mount"]
        worst.append(["gel mount", f"{g['worst_mm']:.3f} mm, {g['worst_deg']:.4f}°",
                      f"{g['z_spread_trans']:.2f} / {g['z_spread_rot']:.2f}"])
        print()
        print(markdown_table(["calibration", f"worst of {len(sessions)} seeds", "error/σ RMS (trans / rot)"], worst))
        print()
        forms = [[c, m, f"{mm:.3f}", f"{deg:.4f}"] for c, v in summary["cameras"].items()
                 for m, (mm, deg) in v["closed_forms_worst"].items()]
        print(markdown_table(["camera", "closed form", "worst mm", "worst deg"], forms))
        print("\n".join([*result.failure_lines(), result.describe()]))
    if args.json:
        write_document(args.json, final_document(result, {"summary": summary, "sessions": sessions}, plan_args,
                                                 len(trials)))
    return 0
