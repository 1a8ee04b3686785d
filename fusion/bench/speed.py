"""``vtloc bench speed``: per-stage cost and the replay real-time factor, paper vs improved.

One run measures, each on the same seeded inputs for both methods:

- ``poe``: the per-pair time of the paper's Algorithm 1 and of the improved POE, on consecutive frame pairs
  of a seeded open-loop descent over the exact textured table plane (``bench poe --world planar``);
- ``edges``: the per-solve time of the paper's edge method and of the improved one, on the seeded views of
  ``bench edges`` (the paper's method renders on every cost evaluation: keep ``--edge-trials`` small);
- ``tactile``: the per-touch time of the paper's pyramid alignment (the pipeline's levels and iterations)
  and of the improved one, on the same seeded touches of a textured patch, each from the same prior a
  few millimetres and degrees off;
- ``isam``: the iSAM2 update time per keyframe at 100 and 1,000 keyframes (``bench isam``'s synthetic
  descent), and ``flat_ratio`` = the last-100 median at the largest size over the median at the smallest;
- ``replay``: a sim log (written once into a temp dir, or ``--log``) replayed through ``vtloc replay``'s
  code path in a process of its own (``replay_probe``), with all modes and then ``fused`` alone;
  ``real_time_factor`` = log duration / replay wall time, ``cpu_s_per_log_s`` = process CPU (all threads)
  per second of log, ``peak_rss_mb`` = that process's peak resident memory, with the per-frontend
  breakdown from the pipeline's ``timings_ms``;
- ``demo``: ``vtloc demo`` in a child process: wall, CPU and peak resident memory.

The goals' figures are also at the top of the JSON: ``poe_ms`` (improved, wall median) beside
``poe_paper_ms``, ``replay_rtf``, ``replay_cpu_s_per_log_s``, ``replay_peak_rss_mb``, the same for
``replay_fused_*``, and ``demo_peak_rss_mb``; ``load_average_start``/``_end`` say how busy the machine was.

The machine may be shared, so every figure is given as wall clock and as this process's CPU time
(``time.process_time``) side by side; the ratios are improved over paper (below 1: improved is faster).
The modules replay imports lazily are imported before its clock starts (``import_s``, a one-time cost of
the CLI; the peak RSS includes them). Simulating the default log (the ``paper`` scenario, 10.8 s,
replanned toward the truth at waypoint 80 so that the touch lands on the object) takes minutes on a
2-core machine: ``vtloc sim --oracle-replan-at 80 --out LOG`` once, then ``--log LOG`` reuses it.
``--modes fused`` times replay without the vision and sequential estimators (and without the paper's
edge pose and tactile aligner at the touch) instead of both.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

SECTIONS = ("poe", "edges", "tactile", "isam", "replay", "demo")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--only", default=",".join(SECTIONS),
                        help="comma list of poe,edges,tactile,isam,replay,demo (default: all)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--poe-pairs", type=int, default=20, help="frame pairs timed per POE method (default 20)")
    parser.add_argument("--edge-trials", type=int, default=1,
                        help="seeded views per object, each solved by both methods (default 1; the paper's is slow)")
    parser.add_argument("--edge-objects", nargs="+", default=None,
                        help="objects for the edge views (default: bench edges' six)")
    parser.add_argument("--touches", type=int, default=1,
                        help="seeded touches, each aligned by both methods (default 1; the paper's takes ~40 s)")
    parser.add_argument("--keyframes", type=int, nargs="+", default=[100, 1000],
                        help="iSAM2 graph sizes (default: 100 1000)")
    parser.add_argument("--log", type=Path, default=None, help="replay this log instead of simulating one")
    parser.add_argument("--object", default=None, help="replay's --object (default: from the log's metadata)")
    parser.add_argument("--sim-object", default="box_cutter", help="object of the simulated log (default: box_cutter)")
    parser.add_argument("--sim-scenario", default="paper", help="scenario of the simulated log (default: paper)")
    parser.add_argument("--sim-start-height-m", type=float, default=None,
                        help="override the scenario's start height (a shorter log, for a quick check)")
    parser.add_argument("--sim-waypoints", type=int, default=None, help="override the scenario's waypoint count")
    parser.add_argument("--batch", action="store_true", help="replay with the batch solver")
    parser.add_argument("--modes", type=_replay_modes, default=None,
                        help="replay's --modes (default: all three, then fused alone)")
    parser.add_argument("--json", metavar="PATH", help="write the figures as JSON (- for stdout)")


def _replay_modes(text: str) -> tuple[str, ...]:
    from vtloc.fusion.estimator.estimator import parse_modes  # replay's own check

    try:
        return parse_modes(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


class Clock:
    """Wall and process CPU time of a block, in ms."""

    def __enter__(self):
        self._w, self._c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.wall_ms = 1e3 * (time.perf_counter() - self._w)
        self.cpu_ms = 1e3 * (time.process_time() - self._c)
        return False


def _median(v) -> float:
    return float(np.median(v)) if len(v) else float("nan")


def _ratio(a: float, b: float) -> float:
    return float(a / b) if b and np.isfinite(a) and np.isfinite(b) else float("nan")


def _pair_stats(paper_wall, paper_cpu, improved_wall, improved_cpu) -> dict:
    p, i = _median(paper_wall), _median(improved_wall)
    pc, ic = _median(paper_cpu), _median(improved_cpu)
    return {"paper_median_ms": p, "improved_median_ms": i, "ratio_improved_over_paper": _ratio(i, p),
            "paper_median_cpu_ms": pc, "improved_median_cpu_ms": ic, "ratio_improved_over_paper_cpu": _ratio(ic, pc)}


# -------------------------------------------------------------------------------------------------- POE
def poe_pairs(n_pairs: int, seed: int, camera: str = "rgbd", to_waypoint: int = 75):
    """``n_pairs`` consecutive frame pairs spread over a seeded planar descent: (f0, f1, world_T_cam0)."""
    from vtloc.frontends.core.rig import load_rig
    from vtloc.fusion.bench.poe import descent_frames, make_world
    from vtloc.sim.world.scenario import load_scenario

    rig, scenario = load_rig(), load_scenario("paper")
    world = make_world(SimpleNamespace(world="planar", camera=camera, object=None), seed, scenario, rig)
    frames = descent_frames(world, camera, to_waypoint)
    if len(frames) < 2:
        raise RuntimeError(f"the planar descent gave {len(frames)} frames of {camera}")
    starts = np.unique(np.linspace(0, len(frames) - 2, max(1, n_pairs)).round().astype(int))
    cam = rig.camera(camera)
    hand_T_cam = cam.hand_T_cam.matrix()
    return cam, [(frames[k][0], frames[k + 1][0], frames[k][1] @ hand_T_cam) for k in starts]


def bench_poe(n_pairs: int, seed: int) -> dict:
    from vtloc.frontends.poe.paper import PaperPOEConfig, estimate_poe_paper
    from vtloc.fusion.pipeline.headings import compute_heading

    cam, pairs = poe_pairs(n_pairs, seed)
    paper_cfg = PaperPOEConfig(seed=seed)
    times = {m: ([], []) for m in ("paper", "improved")}
    valid = {m: 0 for m in times}
    for f0, f1, world_T_cam0 in pairs:
        with Clock() as c:
            h = estimate_poe_paper(f0.rgb, f1.rgb, stamp0_ns=f0.stamp_ns, stamp1_ns=f1.stamp_ns,
                                   camera_id=cam.name, config=paper_cfg)
        times["paper"][0].append(c.wall_ms)
        times["paper"][1].append(c.cpu_ms)
        valid["paper"] += bool(h.valid)
        with Clock() as c:
            h = compute_heading(f0, f1, cam, world_T_cam0)     # the pipeline's own call (normal from FK)
        times["improved"][0].append(c.wall_ms)
        times["improved"][1].append(c.cpu_ms)
        valid["improved"] += bool(h.valid)
    out = _pair_stats(times["paper"][0], times["paper"][1], times["improved"][0], times["improved"][1])
    out.update(pairs=len(pairs), camera=cam.name, image_px=[cam.width, cam.height],
               paper_valid=valid["paper"], improved_valid=valid["improved"])
    return out


# ------------------------------------------------------------------------------------------------ edges
def bench_edges(trials_per_object: int, seed: int, objects=None) -> dict:
    from vtloc.fusion.bench.edges import OBJECTS, run_bench

    objects = tuple(objects or OBJECTS)
    res = run_bench(objects, trials_per_object, seed, methods=("improved", "paper"), progress=True)
    imp, pap = res["methods"]["improved"], res["methods"]["paper"]
    out = _pair_stats(pap["solve_ms"], pap["solve_cpu_ms"], imp["solve_ms"], imp["solve_cpu_ms"])
    out.update(solves=len(imp["solve_ms"]), objects=list(objects), trials_per_object=trials_per_object,
               paper_success_rate=pap["success_rate"], improved_success_rate=imp["success_rate"])
    return out


# ---------------------------------------------------------------------------------------------- tactile
def bench_tactile(n_touches: int, seed: int) -> dict:
    from vtloc.frontends.core.rig import load_rig
    from vtloc.frontends.tactile.align import align
    from vtloc.frontends.tactile.paper import PaperSettings, align_paper
    from vtloc.fusion.bench.tactile import random_prior, seeded_touch
    from vtloc.fusion.pipeline.settings import PipelineSettings
    from vtloc.sim.standins.tactile_patches import make_patch

    gel = load_rig().gelsight
    pipeline = PipelineSettings()
    paper = PaperSettings(levels=tuple(pipeline.paper_levels), max_iterations=pipeline.paper_iterations)
    mesh = make_patch("textured", seed=seed)
    rng = np.random.default_rng(seed)
    times = {m: ([], []) for m in ("paper", "improved")}
    valid = {m: 0 for m in times}
    for _ in range(max(1, n_touches)):
        T_true, maps = seeded_touch(mesh, gel, rng)
        prior = random_prior(T_true, rng, 3.0, 3.0)
        args = (maps.depth_mm, maps.normals, maps.mask, mesh, prior, gel)
        for method in ("paper", "improved"):
            with Clock() as c:
                meas = align_paper(*args, settings=paper) if method == "paper" else align(*args)
            times[method][0].append(c.wall_ms)
            times[method][1].append(c.cpu_ms)
            valid[method] += bool(meas.valid)
    out = _pair_stats(times["paper"][0], times["paper"][1], times["improved"][0], times["improved"][1])
    out.update(touches=max(1, n_touches), patch="textured", paper_valid=valid["paper"],
               improved_valid=valid["improved"])
    return out


# ------------------------------------------------------------------------------------------------ iSAM2
def bench_isam(sizes, seed: int) -> dict:
    from vtloc.fusion.bench.isam import run_size

    keys = ("median_update_ms", "p95_update_ms", "last100_median_update_ms",
            "median_update_cpu_ms", "p95_update_cpu_ms", "last100_median_update_cpu_ms")
    out: dict = {}
    for n in sizes:
        r = run_size(n, seed)
        out[str(n)] = {k: r[k] for k in ("keyframes", *keys)}
    small, large = out[str(min(sizes))], out[str(max(sizes))]
    # flat: the last 100 updates of the big graph cost about what the small graph's updates cost
    out["flat_ratio"] = _ratio(large["last100_median_update_ms"], small["median_update_ms"])
    out["flat_ratio_cpu"] = _ratio(large["last100_median_update_cpu_ms"], small["median_update_cpu_ms"])
    return out


# ----------------------------------------------------------------------------------------------- replay
def write_sim_log(path: Path, object_name: str, scenario: str, seed: int, start_height_m=None, waypoints=None):
    from vtloc.fusion.session.sim import record_sim_run
    from vtloc.sim.world.scenario import load_scenario

    overrides = {k: v for k, v in (("start_height_m", start_height_m), ("waypoints", waypoints)) if v is not None}
    # replanned toward the truth at the paper's last correction, so that the replay aligns a real touch
    n = waypoints or load_scenario(scenario).waypoints
    return record_sim_run(path, object_name=object_name, scenario=scenario, seed=seed,
                          scenario_overrides=overrides or None, progress=True, oracle_replan_at=max(1, int(0.8 * n)))


# "tactile" holds align, align_paper and paper_vision
DISJOINT_STAGES = ("poe", "edge_images", "edges", "tactile", "update")


def replay_figures(summary: dict, wall_s: float, cpu_s: float) -> dict:
    """The real-time factor and the breakdown from a ``replay_log`` summary and the measured times.

    ``breakdown_ms`` holds the pipeline's stage totals (wall clock); ``wait_inputs``, the time the
    pipeline waited for the reader thread; ``other``, the rest of the replay wall time (estimator
    bookkeeping per robot state, writing estimates, the final solve and scoring). ``copy_inputs`` (the
    copy of the inputs into the output log, on the reader thread) and ``poe_worker`` (the headings
    computed ahead) run beside the pipeline, so they are not part of the sum; ``poe`` is the pipeline's
    own time on headings, waiting for the worker included.
    """
    duration = summary.get("log_duration_s")
    timings = summary["diagnostics"]["timings_ms"]
    breakdown = {k: float(v.get("total") or 0.0) for k, v in timings.items()}
    breakdown["copy_inputs"] = 1e3 * float(summary.get("copy_inputs_s") or 0.0)
    breakdown["wait_inputs"] = 1e3 * float(summary.get("wait_inputs_s") or 0.0)
    breakdown["poe_worker"] = float((summary.get("headings_ahead") or {}).get("worker_ms_total") or 0.0)
    accounted = sum(breakdown.get(k, 0.0) for k in (*DISJOINT_STAGES, "wait_inputs"))
    breakdown["other"] = max(0.0, 1e3 * wall_s - accounted)
    return {"log_duration_s": duration, "wall_s": wall_s, "cpu_s": cpu_s,
            "real_time_factor": _ratio(duration, wall_s) if duration else float("nan"),
            "real_time_factor_cpu": _ratio(duration, cpu_s) if duration else float("nan"),
            "breakdown_ms": breakdown,
            "breakdown_n": {k: int(v.get("n") or 0) for k, v in timings.items()}}


def run_probe(log_path: Path, out: Path, *, modes=None, batch: bool = False, object_name=None) -> dict:
    """``replay_probe`` in a child process: the replay's summary, wall, CPU and the process's peak RSS."""
    import json
    import subprocess

    cmd = [sys.executable, "-m", "vtloc.fusion.bench.replay_probe", str(log_path), str(out)]
    if modes:
        cmd += ["--modes", ",".join(modes)]
    if batch:
        cmd.append("--batch")
    if object_name:
        cmd += ["--object", object_name]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"the replay probe failed ({done.returncode}): {done.stderr.strip()[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def bench_replay(args, log_path: Path, modes=None, sim=None) -> dict:
    """The replay of ``log_path`` in a child process: ``replay_figures`` plus the peak RSS of that process
    and the CPU seconds per second of log."""
    with tempfile.TemporaryDirectory(prefix="vtloc_speed_") as tmp:
        probe = run_probe(log_path, Path(tmp) / "replay.mcap", modes=modes, batch=args.batch,
                          object_name=args.object)
    summary = probe["summary"]
    out = replay_figures(summary, probe["wall_s"], probe["cpu_s"])
    duration = out["log_duration_s"]
    out.update(log=str(args.log) if args.log else None, batch=bool(args.batch), import_s=probe["import_s"],
               modes=sorted(summary["modes"]), peak_rss_mb=probe["peak_rss_mb"],
               cpu_s_per_log_s=_ratio(probe["cpu_s"], duration) if duration else float("nan"),
               sim_wall_s=None if sim is None else sim.wall_s,
               trans_mm=summary.get("trans_mm"), rot_deg=summary.get("rot_deg"))
    return out


def bench_demo(command: list[str] | None = None) -> dict:
    """``vtloc demo`` (or ``command``) in a child process: its wall and CPU time and peak RSS (``os.wait4``'s
    account of the child)."""
    import subprocess

    with tempfile.TemporaryDirectory(prefix="vtloc_speed_demo_") as tmp:
        t0 = time.perf_counter()
        cmd = command or [sys.executable, "-m", "vtloc.fusion.cli.main", "demo", "--out-dir", tmp]
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        _, status, usage = os.wait4(proc.pid, 0)
        wall_s = time.perf_counter() - t0
        stderr = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
        proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(f"vtloc demo failed ({proc.returncode}): {stderr.strip()[-2000:]}")
    return {"wall_s": wall_s, "cpu_s": usage.ru_utime + usage.ru_stime, "peak_rss_mb": usage.ru_maxrss / 1024.0}


def headline(result: dict) -> dict:
    """The figures the speed goals are stated in, at the top of the JSON (None where a section did not run)."""
    poe, rep, fused, demo = (result.get(k) or {} for k in ("poe", "replay", "replay_fused", "demo"))
    tactile = result.get("tactile") or {}
    return {"poe_ms": poe.get("improved_median_ms"), "poe_cpu_ms": poe.get("improved_median_cpu_ms"),
            "tactile_ms": tactile.get("improved_median_ms"), "tactile_paper_ms": tactile.get("paper_median_ms"),
            "poe_paper_ms": poe.get("paper_median_ms"), "poe_paper_cpu_ms": poe.get("paper_median_cpu_ms"),
            "replay_modes": rep.get("modes"), "replay_rtf": rep.get("real_time_factor"),
            "replay_rtf_cpu": rep.get("real_time_factor_cpu"), "replay_cpu_s_per_log_s": rep.get("cpu_s_per_log_s"),
            "replay_peak_rss_mb": rep.get("peak_rss_mb"),
            "replay_fused_rtf": fused.get("real_time_factor"),
            "replay_fused_cpu_s_per_log_s": fused.get("cpu_s_per_log_s"),
            "replay_fused_peak_rss_mb": fused.get("peak_rss_mb"), "demo_peak_rss_mb": demo.get("peak_rss_mb")}


# ---------------------------------------------------------------------------------------------- command
def _tables(result: dict) -> str:
    from vtloc.fusion.eval.report import markdown_table

    parts = []
    rows = []
    for key, unit in (("poe", "per pair"), ("edges", "per solve"), ("tactile", "per touch")):
        if key in result:
            r = result[key]
            rows.append([f"{key} ({unit})", r["paper_median_ms"], r["improved_median_ms"],
                         r["ratio_improved_over_paper"], r["paper_median_cpu_ms"], r["improved_median_cpu_ms"],
                         r["ratio_improved_over_paper_cpu"]])
    if rows:
        parts.append(markdown_table(["stage", "paper ms", "improved ms", "improved/paper", "paper CPU ms",
                                     "improved CPU ms", "improved/paper CPU"], rows))
    if "isam" in result:
        r = result["isam"]
        sizes = [k for k in r if k.isdigit()]
        parts.append(markdown_table(
            ["keyframes", "update median ms", "p95 ms", "last-100 median ms", "CPU median ms", "CPU p95 ms"],
            [[r[k]["keyframes"], r[k]["median_update_ms"], r[k]["p95_update_ms"],
              r[k]["last100_median_update_ms"], r[k]["median_update_cpu_ms"], r[k]["p95_update_cpu_ms"]]
             for k in sizes]) + f"\n\nflat ratio (last-100 at {max(sizes, key=int)} / median at "
                                f"{min(sizes, key=int)}): {r['flat_ratio']:.3g} (CPU {r['flat_ratio_cpu']:.3g})")
    replays = [(k, result[k]) for k in ("replay", "replay_fused") if k in result]
    if replays:
        parts.append(markdown_table(
            ["replay modes", "log s", "wall s", "CPU s", "real-time factor", "RTF (CPU)", "CPU s per log s",
             "peak RSS MB"],
            [[",".join(r["modes"]), r["log_duration_s"], r["wall_s"], r["cpu_s"], r["real_time_factor"],
              r["real_time_factor_cpu"], r["cpu_s_per_log_s"], r["peak_rss_mb"]] for _, r in replays]))
    if "demo" in result:
        d = result["demo"]
        parts.append(markdown_table(["vtloc demo", "wall s", "CPU s", "peak RSS MB"],
                                    [["demo", d["wall_s"], d["cpu_s"], d["peak_rss_mb"]]]))
    if "replay" in result:
        r = result["replay"]
        beside = ("copy_inputs", "poe_worker")
        parts.append(markdown_table(["replay stage", "total ms", "calls"],
                                    [[f"{k} (beside)" if k in beside else k, v, r["breakdown_n"].get(k, "")]
                                     for k, v in r["breakdown_ms"].items()])
                     + "\n\n(beside: on the reader and POE threads, overlapping the pipeline; not in the wall "
                       "time's sum)")
    return "\n\n".join(parts)


def run(args: argparse.Namespace) -> int:
    from vtloc.fusion.eval.report import write_json

    only = [s for s in args.only.split(",") if s]
    unknown = set(only) - set(SECTIONS)
    if unknown:
        print(f"vtloc bench speed: --only takes {','.join(SECTIONS)}, got {sorted(unknown)}", file=sys.stderr)
        return 2
    result: dict = {"bench": "speed", "seed": args.seed, "load_average_start": list(os.getloadavg())}
    if "poe" in only:
        result["poe"] = bench_poe(args.poe_pairs, args.seed)
    if "edges" in only:
        result["edges"] = bench_edges(args.edge_trials, args.seed, args.edge_objects)
    if "tactile" in only:
        result["tactile"] = bench_tactile(args.touches, args.seed)
    if "isam" in only:
        result["isam"] = bench_isam(args.keyframes, args.seed)
    if "replay" in only:
        with tempfile.TemporaryDirectory(prefix="vtloc_speed_log_") as tmp:
            log_path, sim = args.log, None
            if log_path is None:
                log_path = Path(tmp) / "sim.mcap"
                sim = write_sim_log(log_path, args.sim_object, args.sim_scenario, args.seed,
                                    args.sim_start_height_m, args.sim_waypoints)
            result["replay"] = bench_replay(args, log_path, args.modes, sim)
            if args.modes is None:
                result["replay_fused"] = bench_replay(args, log_path, ("fused",))
    if "demo" in only:
        result["demo"] = bench_demo()
    result.update(headline(result), load_average_end=list(os.getloadavg()))
    print(_tables(result))
    if args.json:
        write_json(args.json, result)
    sys.stdout.flush()
    return 0
