"""``vtloc bench tactile``: tactile alignment on simulated touches, the paper's method vs improved.

Seeded touches on four procedural patch classes (``vtloc.sim.standins.tactile_patches``): textured, ridge, flat
and repetitive (a row of teeth with a 1.2 mm period). Each trial presses the patch 0.4–0.8 mm into the
gel at a random in-plane offset and turn and starts both aligners from a prior at the vision level: up to
5 mm and 3° off (for the repetitive class, up to one period and 3°, the acceptance protocol). The maps
the aligners get come from one of two sources (``--source``):
- ``maps``: the reconstruction's output synthesized from the true indentation (gel low-pass, depth and
  normal noise): the aligner's own accuracy, free of the reconstruction's bias;
- ``gelsight``: the whole chain of a real touch: the raw image from the GelSight simulator (real
  calibration tables), reconstructed with the rig's calibration (``--calib``), then aligned. Its errors
  are what sets the rig's ``systematic_rot_deg``, ``systematic_trans_mm`` and ``systematic_depth_mm``.

Figures per class and method: ``median_trans_mm``, ``median_rot_deg``, ``success_rate`` (< 1 mm and < 1°),
``median_ms`` (wall) and ``median_cpu_ms`` (this process's CPU time), the reported ``rank`` (most common),
``median_chi2`` (the error's Mahalanobis norm under the reported information: about the rank when the
information is honest), ``within_gate_rate`` (the share the estimator's χ² gate would accept), and
- for flat patches, the errors split into the directions a plane observes (distance along its normal,
  two tilts) and those it cannot (in-plane shift, turn about the normal), with whether the estimate
  moved farther than the prior in the latter;
- for ridges, the along-ridge error against the prior's;
- for repetitive patches, whether the truth is among the candidates.
The paper's method runs on fewer trials and a shorter pyramid (levels 2–4; level 0 and 1 renders make
one of its finite-difference iterations cost seconds here); both are reported in the JSON.

Each trial draws its touch from its own generator, seeded by (seed, class, trial index), so it is a pure
function of those (``tactile_trial``): the paper's trial i meets the same touch as the improved one's, and
``--workers N`` runs the trials as Ray tasks with the same results (the timings aside: trials that run
side by side share the cores).
"""

from __future__ import annotations

import argparse
import functools
import logging
import sys
import time
from collections import Counter

import numpy as np

from vtloc.fusion.sweep.options import add_sweep_arguments

log = logging.getLogger(__name__)

CLASSES = {"textured": "textured", "ridge": "ridge", "flat": "flat", "repetitive": "teeth"}
SUCCESS_MM, SUCCESS_DEG = 1.0, 1.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trials", type=int, default=20, help="trials per class, improved (default 20)")
    parser.add_argument("--paper-trials", type=int, default=2, help="trials per class, paper's method (default 2)")
    parser.add_argument("--paper-levels", default="2,3,4", help="pyramid levels of the paper's method")
    parser.add_argument("--paper-iterations", type=int, default=15, help="gradient steps of the paper's method")
    parser.add_argument("--classes", default=",".join(CLASSES), help="comma list of " + ",".join(CLASSES))
    parser.add_argument("--max-trans-mm", type=float, default=5.0, help="prior translation error bound")
    parser.add_argument("--max-rot-deg", type=float, default=3.0, help="prior rotation error bound")
    parser.add_argument("--source", choices=("maps", "gelsight"), default="maps",
                        help="maps: synthesized reconstruction maps; gelsight: simulated raw image, reconstructed")
    parser.add_argument("--calib", default="default", help="calibration for --source gelsight (default: shipped)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="write the figures as JSON to PATH ('-' = stdout)")
    add_sweep_arguments(parser)


def random_prior(T_true: np.ndarray, rng: np.random.Generator, max_mm: float, max_deg: float) -> np.ndarray:
    """The truth perturbed by a uniform-direction rotation ≤ max_deg and translation ≤ max_mm."""
    from vtloc.frontends.tactile.info import retract

    w = rng.standard_normal(3)
    v = rng.standard_normal(3)
    w *= np.radians(max_deg) * rng.uniform() / np.linalg.norm(w)
    v *= max_mm / 1000.0 * rng.uniform() / np.linalg.norm(v)
    return retract(T_true, np.concatenate([w, v]))


def split_error(T_true: np.ndarray, T: np.ndarray) -> dict[str, float]:
    """Error of T in the patch's own axes (obj z is its normal, obj y the ridge and teeth direction)."""
    from vtloc.frontends.tactile.info import local

    e = local(T_true, T)
    return {
        "tilt_deg": float(np.degrees(np.hypot(e[0], e[1]))),
        "distance_mm": float(abs(e[5]) * 1000.0),
        "turn_deg": float(np.degrees(abs(e[2]))),
        "inplane_mm": float(np.hypot(e[3], e[4]) * 1000.0),
        "along_y_mm": float(abs(e[4]) * 1000.0),
    }


def seeded_touch(mesh, gel_cfg, rng: np.random.Generator, chain=None):
    """(true ``gel_T_obj``, reconstruction maps) of a touch drawn from ``rng``: pressed 0.4–0.8 mm, turned up
    to 5° and shifted up to 3 mm; ``chain`` = (GelSightSimulator, calibration) renders and reconstructs it."""
    from vtloc.sim.standins.tactile_patches import gelsight_touch, touch, touching_pose

    T_true = touching_pose(mesh, gel_cfg, press_mm=rng.uniform(0.4, 0.8), rotvec_deg=rng.uniform(-5, 5, 3),
                           offset_mm=rng.uniform(-3, 3, 2))
    if chain is None:
        return T_true, touch(mesh, T_true, gel_cfg, rng=rng)
    return T_true, gelsight_touch(mesh, T_true, *chain, stamp_ns=int(rng.integers(1, 2**40)))


def run_trial(align_fn, kind: str, mesh, gel_cfg, rng: np.random.Generator, args, chain=None) -> dict:
    """One touch; ``chain`` = (GelSightSimulator, calibration) renders and reconstructs it (``--source gelsight``)."""
    from vtloc.frontends.core.poses import pose_distance_m_rad
    from vtloc.sim.standins.tactile_patches import TEETH_PERIOD_MM

    T_true, maps = seeded_touch(mesh, gel_cfg, rng, chain)
    max_mm = min(args.max_trans_mm, TEETH_PERIOD_MM) if kind == "teeth" else args.max_trans_mm
    prior = random_prior(T_true, rng, max_mm, args.max_rot_deg)
    t0, c0 = time.perf_counter(), time.process_time()
    meas = align_fn(maps.depth_mm, maps.normals, maps.mask, mesh, prior, gel_cfg)
    ms = (time.perf_counter() - t0) * 1000.0
    # CPU time of this process (all its threads): what the alignment costs when the machine is shared.
    out = {"ms": ms, "cpu_ms": (time.process_time() - c0) * 1000.0, "valid": meas.valid, "rank": meas.rank,
           "quality": meas.quality, "reason": meas.reason}
    if not meas.valid:
        return out
    dt, dr = pose_distance_m_rad(T_true, meas.gel_T_obj)
    out.update(trans_mm=dt * 1000.0, rot_deg=float(np.degrees(dr)), est=split_error(T_true, meas.gel_T_obj),
               prior=split_error(T_true, prior))
    # How honest the information is: the error's Mahalanobis norm (≈ rank on average if calibrated).
    from vtloc.frontends.tactile.info import local

    e = local(T_true, meas.gel_T_obj)
    out["chi2"] = float(e @ meas.information @ e)
    hits = [pose_distance_m_rad(T_true, c.gel_T_obj) for c in meas.candidates]
    out["truth_in_candidates"] = any(t * 1000.0 < SUCCESS_MM and np.degrees(r) < SUCCESS_DEG for t, r in hits)
    out["n_candidates"] = len(meas.candidates)
    return out


def summarize(kind: str, trials: list[dict]) -> dict:
    ok = [t for t in trials if t["valid"]]
    s = {"trials": len(trials), "valid_rate": len(ok) / max(1, len(trials)),
         "median_ms": float(np.median([t["ms"] for t in trials])) if trials else float("nan"),
         "median_cpu_ms": float(np.median([t["cpu_ms"] for t in trials])) if trials else float("nan"),
         "rank": Counter(t["rank"] for t in trials).most_common(1)[0][0] if trials else 0,
         "ranks": dict(Counter(t["rank"] for t in trials))}
    if not ok:
        return s | {"median_trans_mm": float("nan"), "median_rot_deg": float("nan"), "success_rate": 0.0}
    s["median_trans_mm"] = float(np.median([t["trans_mm"] for t in ok]))
    s["median_rot_deg"] = float(np.median([t["rot_deg"] for t in ok]))
    s["median_chi2"] = float(np.median([t["chi2"] for t in ok]))
    # The estimator's gate (chi-square at 0.999 per rank): the share of valid touches whose true error
    # it would accept. Far below 1 means the information claims more than the touch knows.
    from scipy.stats import chi2

    s["within_gate_rate"] = sum(t["chi2"] <= chi2.ppf(0.999, max(1, t["rank"])) for t in ok) / len(ok)
    s["success_rate"] = sum(t["trans_mm"] < SUCCESS_MM and t["rot_deg"] < SUCCESS_DEG for t in ok) / len(trials)
    if kind == "flat":
        s["max_distance_mm"] = max(t["est"]["distance_mm"] for t in ok)
        s["max_tilt_deg"] = max(t["est"]["tilt_deg"] for t in ok)
        s["measured_within_0.1mm_0.3deg"] = sum(
            t["est"]["distance_mm"] <= 0.1 and t["est"]["tilt_deg"] <= 0.3 for t in ok) / len(ok)
        s["unobserved_no_farther_than_prior"] = sum(
            t["est"]["inplane_mm"] <= t["prior"]["inplane_mm"] + 1e-3
            and t["est"]["turn_deg"] <= t["prior"]["turn_deg"] + 1e-3 for t in ok) / len(ok)
    if kind == "ridge":
        s["along_ridge_no_farther_than_prior"] = sum(
            t["est"]["along_y_mm"] <= t["prior"]["along_y_mm"] + 1e-3 for t in ok) / len(ok)
    if kind == "teeth":
        s["truth_in_candidates_rate"] = sum(t["truth_in_candidates"] for t in ok) / len(trials)
        s["median_candidates"] = float(np.median([t["n_candidates"] for t in ok]))
    return s


@functools.lru_cache(maxsize=8)
def _patch(kind: str, seed: int):
    from vtloc.sim.standins.tactile_patches import make_patch

    return make_patch(kind, seed=seed)


@functools.lru_cache(maxsize=4)
def _chain(seed: int, calib: str):
    """(GelSightSimulator, calibration) for ``--source gelsight``; its noise depends on (seed, stamp) only."""
    import dataclasses

    from vtloc.frontends.core.rig import load_rig
    from vtloc.frontends.gelsight.calibration import calibration_for
    from vtloc.sim.world.gelsight import GelSightSimulator

    gel_cfg = load_rig().gelsight
    return (GelSightSimulator(gel_cfg, seed=seed), calibration_for(dataclasses.replace(gel_cfg, calibration=calib)))


def tactile_trial(cls: str, method: str, index: int, seed: int, max_trans_mm: float, max_rot_deg: float,
                  source: str, calib: str, paper_levels: tuple[int, ...], paper_iterations: int) -> dict:
    """Trial ``index`` of a class and method: its own touch, drawn from (seed, class, index)."""
    from types import SimpleNamespace

    from vtloc.frontends.core.rig import load_rig
    from vtloc.frontends.tactile.align import align
    from vtloc.frontends.tactile.paper import PaperSettings, align_paper

    kind = CLASSES[cls]
    if method == "paper":
        settings = PaperSettings(levels=tuple(paper_levels), max_iterations=paper_iterations)

        def fn(*a):
            return align_paper(*a, settings=settings)
    else:
        fn = align
    rng = np.random.default_rng([seed, list(CLASSES).index(cls), index])
    bounds = SimpleNamespace(max_trans_mm=max_trans_mm, max_rot_deg=max_rot_deg)
    chain = _chain(seed, calib) if source == "gelsight" else None
    return run_trial(fn, kind, _patch(kind, seed + 1), load_rig().gelsight, rng, bounds, chain)


def run(args: argparse.Namespace) -> int:
    from vtloc.frontends.core.rig import load_rig
    from vtloc.fusion.eval.report import markdown_table
    from vtloc.fusion.sweep.document import write_document
    from vtloc.fusion.sweep.engine import Trial, final_document
    from vtloc.fusion.sweep.options import sweep_from_args

    gel_cfg = load_rig().gelsight
    classes = [c.strip() for c in args.classes.split(",") if c.strip()]
    unknown = [c for c in classes if c not in CLASSES]
    if unknown:
        print(f"bench tactile: unknown classes {unknown}; choose from {list(CLASSES)}", file=sys.stderr)
        return 2
    paper_levels = tuple(int(v) for v in args.paper_levels.split(","))
    common = {"seed": args.seed, "max_trans_mm": args.max_trans_mm, "max_rot_deg": args.max_rot_deg,
              "source": args.source, "calib": args.calib, "paper_levels": paper_levels,
              "paper_iterations": args.paper_iterations}
    trials, groups = [], {}
    for cls in classes:
        for method, n in (("improved", args.trials), ("paper", args.paper_trials)):
            for i in range(max(0, n)):
                trials.append(Trial(f"{cls}/{method}/{i}", tactile_trial,
                                    {"cls": cls, "method": method, "index": i, **common}, args.seed))
                groups[trials[-1].key] = (cls, method)
    plan_args = {"bench": "tactile", "classes": classes, "trials": args.trials, "paper_trials": args.paper_trials,
                 **common}

    def grouped(outcomes) -> dict[tuple[str, str], list[dict]]:
        by_key = {o.key: o for o in outcomes}
        out: dict[tuple[str, str], list[dict]] = {}
        for t in trials:
            o = by_key.get(t.key)
            if o is not None and o.ok:
                out.setdefault(groups[t.key], []).append(o.result)
        return out

    result = sweep_from_args(args, trials, plan_args, desc="tactile",
                             document=lambda outcomes: {"partial": {f"{c}/{m}": v
                                                                    for (c, m), v in grouped(outcomes).items()}})
    results: dict[str, dict] = {}
    rows = []
    done = grouped(result.outcomes)
    for cls in classes:
        kind = CLASSES[cls]
        results[cls] = {}
        for method, n in (("improved", args.trials), ("paper", args.paper_trials)):
            if n <= 0 or (cls, method) not in done:
                continue
            summ = summarize(kind, done[(cls, method)])
            results[cls][method] = summ
            extra = {"flat": "measured_within_0.1mm_0.3deg", "ridge": "along_ridge_no_farther_than_prior",
                     "teeth": "truth_in_candidates_rate"}.get(kind)
            rows.append([cls, method, summ["trials"], summ.get("median_trans_mm"), summ.get("median_rot_deg"),
                         summ.get("success_rate"), summ.get("median_ms"), summ.get("rank"),
                         summ.get("median_chi2"), summ.get("within_gate_rate"),
                         f"{extra}={summ.get(extra, float('nan')):.2f}" if extra else ""])
    print(markdown_table(["class", "method", "trials", "median_trans_mm", "median_rot_deg", "success_rate",
                          "median_ms", "rank", "median_chi2", "within_gate", "class check"], rows))
    if "improved" in results.get("flat", {}):
        f = results["flat"]["improved"]
        print(f"\nflat, improved: unobserved directions no farther than the prior in "
              f"{f.get('unobserved_no_farther_than_prior', float('nan')):.0%} of trials; "
              f"max distance error {f.get('max_distance_mm', float('nan')):.3f} mm, "
              f"max tilt error {f.get('max_tilt_deg', float('nan')):.3f} deg")
    print("\n".join([*result.failure_lines(), result.describe()]))
    report = {"classes": results, "source": args.source, "calib": args.calib if args.source == "gelsight" else None,
              "systematic": {"rot_deg": gel_cfg.systematic_rot_deg, "trans_mm": gel_cfg.systematic_trans_mm,
                             "depth_mm": gel_cfg.systematic_depth_mm},
              "prior": {"max_trans_mm": args.max_trans_mm, "max_rot_deg": args.max_rot_deg},
              "paper_settings": {"levels": list(paper_levels), "max_iterations": args.paper_iterations},
              "seed": args.seed, "failures": [{"key": o.key, "seed": o.seed, "cause": o.cause}
                                              for o in result.failures]}
    if args.json:
        write_document(args.json, final_document(result, report, plan_args, len(trials)))
    return 0
