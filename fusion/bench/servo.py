"""``vtloc bench servo``: final contact error of the closed-loop approach.

Seeded trials of the ``paper`` scenario: the planned goal is off by a uniform draw in ±10 cm (x and y),
the hand follows the paper's 100-waypoint schedule with corrections at 40 and 80, and the figure is the
lateral distance between the true TCP at the end (with the wrist play) and the true contact point. The
paper corrected ±10 cm to within 5 mm.

``--estimator poe`` uses the POE loop (``--method paper|improved``, both by default; the paper's Algorithm 1
runs across each ``--paper-span-cm`` of travel in a window, 0 for every consecutive pair). The goal's pixel
comes from the oracle target observer (a perfect detector in each image; see ``fusion.servo.OracleTarget``).
``--estimator fused`` runs the fused session instead (``fusion.bench_servo_fused``): the goal comes from
the fused object pose and its contact point once vision is trusted, the improved POE before that; it
needs the sim world. Its options that make a trial cheaper: ``--modes`` (only ``fused`` by default) and
``--hand-speed`` (fewer frames: the demo uses 0.25 m/s).

JSON per method (``fused`` for the fused estimator): ``median_mm``, ``max_mm``, ``trials``, plus each
trial's error and corrections.
"""

from __future__ import annotations

import argparse
import logging
import sys

import numpy as np

from vtloc.fusion.sweep.options import add_sweep_arguments

log = logging.getLogger(__name__)

ESTIMATORS = ("poe", "fused")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--estimator", choices=ESTIMATORS, default="poe", help="what corrects the goal")
    parser.add_argument("--method", choices=("paper", "improved", "both"), default="both",
                        help="POE form (default: both, measured in the same run)")
    parser.add_argument("--paper-span-cm", type=float, default=None,
                        help="poe/paper: Algorithm 1 across each this much travel in a window (default: the paper's "
                             "10 cm window); 0: on every consecutive pair, averaged")
    parser.add_argument("--paper-max-scale", type=float, default=None,
                        help="the paper's POE: shorten spans so each changes the range by at most this ratio "
                             "(default 1.2; 0: spans by travel alone)")
    parser.add_argument("--improved-stride", type=int, default=None,
                        help="poe/improved: register every n-th frame of a window (default 1, every frame; 3: "
                             "about one per cm)")
    parser.add_argument("--scenario", default="paper", help="scenario name or YAML path (default: paper)")
    parser.add_argument("--world", choices=("sim", "planar"), default="sim",
                        help="sim: the full synthetic world; planar: the exact textured-plane stand-in")
    parser.add_argument("--object", default=None, help="object for the sim world (default: the scenario's)")
    parser.add_argument("--trials", type=int, default=20, help="seeded trials per method (default 20)")
    parser.add_argument("--play-deg", type=float, default=None, help="override the scenario's play_deg")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--modes", default="fused",
                        help="fused: estimators run beside the steering fused one, comma-separated (default fused)")
    parser.add_argument("--hand-speed", type=float, default=None,
                        help="fused: override the scenario's hand speed (m/s; fewer frames to render)")
    parser.add_argument("--keyframe-travel", type=float, default=None,
                        help="fused: override the estimator's keyframe spacing (m)")
    parser.add_argument("--replan-at", type=parse_replans, default=None,
                        help="fused: waypoints after the last window where the fused goal alone replans "
                             "(comma-separated; default: vtloc's, 90 of 100; 'none': the paper's schedule)")
    parser.add_argument("--json", default=None, help="write the figures as JSON to PATH ('-' = stdout)")
    add_sweep_arguments(parser)


# The final error's two parts (medians): the FK goal's error, which the servo controls, and the wrist
# play at the last frame, redrawn every camera frame, which nothing steers (σ ≈ lever · play per axis).
SPLIT_HEADERS = ("goal median mm", "play median mm")


def parse_replans(text: str | None) -> tuple[int, ...] | None:
    """``--replan-at``: None (vtloc's schedule), () for 'none' (the paper's), else the listed waypoints."""
    if text is None:
        return None
    if text.strip().lower() == "none":
        return ()
    try:
        return tuple(int(k) for k in text.split(",") if k.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"comma-separated waypoints or 'none', got {text!r}") from None


def _split(summary: dict) -> list:
    return [summary.get("goal_error_median_mm", "n/a"), summary.get("play_offset_median_mm", "n/a")]


def make_world(world_kind: str, scenario, rig, obj, seed: int):
    if world_kind == "planar":
        from vtloc.sim.standins.planar_world import PlanarServoWorld
        from vtloc.sim.world.scenario import draw_goal_error

        rng = np.random.default_rng(seed)
        target = np.array([scenario.placement.x_m, scenario.placement.y_m, scenario.table.z_m])
        return PlanarServoWorld(scenario, rig, target, draw_goal_error(scenario.goal_error, rng), seed=seed)
    from vtloc.sim.world.world import SimWorld

    return SimWorld(scenario, rig, obj or scenario.object, seed=seed)


def run_trial(world_kind: str, scenario, rig, obj, method: str, seed: int, **corrector_options) -> dict:
    """One seeded approach; ``corrector_options`` go to ``POECorrector`` (its defaults otherwise)."""
    from vtloc.fusion.session.servo import OracleTarget, POECorrector, run_servo, world_target

    world = make_world(world_kind, scenario, rig, obj, seed)
    try:
        initial_error = np.asarray(world.initial_goal) - world_target(world)
        corrector = POECorrector(rig, method, OracleTarget(world_target(world)), table_z_m=scenario.table.z_m,
                                 **corrector_options)
        result = run_servo(world, corrector)
        fk = world.motion.current_fk[:3, 3].copy() if hasattr(world, "motion") else None
    finally:
        if hasattr(world, "close"):
            world.close()
    final = result.final_position - result.target
    out = {
        "seed": seed,
        "initial_error_mm": (initial_error[:2] * 1000).round(2).tolist(),
        "final_error_mm": round(result.final_error_m * 1000, 3),
        "final_error_xy_mm": (final[:2] * 1000).round(3).tolist(),
        "goal_error_after_mm": [((c.goal_after - result.target)[:2] * 1000).round(2).tolist()
                                for c in result.corrections],
    }
    if fk is not None:   # the split as in the fused bench: the FK goal's error, and the play at the end
        out["goal_error_mm"] = round(float(np.linalg.norm((fk - result.target)[:2]) * 1000), 3)
        out["play_offset_mm"] = round(float(np.linalg.norm((result.final_position - fk)[:2]) * 1000), 3)
    return out


def load_bench_scenario(name: str, play_deg: float | None):
    """The scenario with ``--play-deg`` applied."""
    from vtloc.sim.world.scenario import load_scenario

    scenario = load_scenario(name)
    if play_deg is not None:
        import dataclasses

        scenario = scenario.with_overrides(play=dataclasses.replace(scenario.play, play_deg=play_deg))
    return scenario


def poe_trial(world_kind: str, scenario: str, play_deg: float | None, obj: str | None, method: str, seed: int,
              options: dict) -> dict:
    """One seeded POE-servo approach from plain arguments (a sweep's trial)."""
    from vtloc.frontends.core.rig import load_rig

    return run_trial(world_kind, load_bench_scenario(scenario, play_deg), load_rig(), obj, method, seed, **options)


def fused_trial(**kwargs) -> dict:
    """One seeded fused-servo approach (a sweep's trial); its wall time is the sweep's to report."""
    from vtloc.fusion.bench.servo_fused import run_fused_trial

    out = run_fused_trial(**kwargs)
    out.pop("wall_s", None)
    return out


def _per_group(plan: list[tuple[str, str]], outcomes) -> dict[str, list]:
    """Finished results by group (method), in plan order; failures are left to the sweep's report."""
    by_key = {o.key: o for o in outcomes}
    groups: dict[str, list] = {}
    for key, group in plan:
        o = by_key.get(key)
        if o is not None and o.ok:
            groups.setdefault(group, []).append(o.result)
    return groups


def run(args: argparse.Namespace) -> int:
    from vtloc.fusion.bench.servo_fused import summarize
    from vtloc.fusion.eval.report import markdown_table
    from vtloc.fusion.sweep.document import write_document
    from vtloc.fusion.sweep.engine import Trial, final_document
    from vtloc.fusion.sweep.options import sweep_from_args

    if args.trials < 1:
        print("vtloc bench servo: --trials must be at least 1", file=sys.stderr)
        return 2
    if args.paper_max_scale is not None and 0 < args.paper_max_scale <= 1:
        print(f"vtloc bench servo: --paper-max-scale must be above 1 (or 0: off), got {args.paper_max_scale}",
              file=sys.stderr)
        return 2
    scenario = load_bench_scenario(args.scenario, args.play_deg)
    if args.estimator == "fused":
        return run_fused(args, scenario)
    from vtloc.fusion.session.servo import IMPROVED_STRIDE, PAPER_MAX_SCALE, PAPER_SPAN_M

    methods = ("paper", "improved") if args.method == "both" else (args.method,)
    options = {}
    if args.paper_span_cm is not None:
        options["paper_span_m"] = args.paper_span_cm / 100.0 if args.paper_span_cm > 0 else None
    if args.paper_max_scale is not None:
        options["paper_max_scale"] = args.paper_max_scale if args.paper_max_scale > 0 else None
    if args.improved_stride is not None:
        options["improved_stride"] = args.improved_stride
    span_m = options.get("paper_span_m", PAPER_SPAN_M)
    out = {"bench": "servo", "estimator": args.estimator, "world": args.world, "scenario": scenario.name,
           "play_deg": scenario.play.play_deg,
           "paper_span_cm": None if span_m is None else span_m * 100.0,
           "paper_max_scale": options.get("paper_max_scale", PAPER_MAX_SCALE),
           "improved_stride": options.get("improved_stride", IMPROVED_STRIDE), "methods": {}}
    plan_args = {"bench": "servo", "estimator": "poe", "methods": list(methods), "world": args.world,
                 "scenario": args.scenario, "play_deg": args.play_deg, "object": args.object, "trials": args.trials,
                 "seed": args.seed, "options": options}
    trials, plan = [], []
    for method in methods:
        for i in range(args.trials):
            seed = args.seed + i
            trials.append(Trial(f"{method}/seed{seed}", poe_trial,
                                {"world_kind": args.world, "scenario": args.scenario, "play_deg": args.play_deg,
                                 "obj": args.object, "method": method, "seed": seed, "options": options}, seed))
            plan.append((trials[-1].key, method))
    result = sweep_from_args(args, trials, plan_args, desc="servo",
                             document=lambda outcomes: {**out, "partial": _per_group(plan, outcomes)})
    rows = []
    for method, done in _per_group(plan, result.outcomes).items():
        summary = summarize(done)
        out["methods"][method] = summary
        rows.append([f"{args.estimator}/{method}", summary["median_mm"], summary["max_mm"], len(done),
                     *_split(summary), "≤ 5 mm"])
    out["failures"] = [{"key": o.key, "seed": o.seed, "cause": o.cause} for o in result.failures]
    print(f"Servo final contact error ({args.world} world, scenario {scenario.name}, "
          f"play {scenario.play.play_deg}°, ±{scenario.goal_error.random_max_m * 100:.0f} cm initial goal error)\n")
    print(markdown_table(["estimator", "median mm", "max mm", "trials", *SPLIT_HEADERS, "paper"], rows))
    print("\n".join([*result.failure_lines(), result.describe()]))
    if args.json:
        write_document(args.json, final_document(result, out, plan_args, len(trials)))
    return 0


def run_fused(args: argparse.Namespace, scenario) -> int:
    """``--estimator fused``: seeded fused sessions (sim world only), the same figures and JSON keys."""
    from vtloc.fusion.bench.servo_fused import summarize
    from vtloc.fusion.eval.report import markdown_table
    from vtloc.fusion.session.servo import final_replans
    from vtloc.fusion.sweep.document import write_document
    from vtloc.fusion.sweep.engine import Trial, final_document
    from vtloc.fusion.sweep.options import sweep_from_args

    if args.world != "sim":
        print("vtloc bench servo: --estimator fused needs --world sim", file=sys.stderr)
        return 2
    modes = tuple(m.strip() for m in args.modes.split(",") if m.strip())
    if "fused" not in modes:
        modes = ("fused", *modes)
    overrides: dict = {} if args.play_deg is None else {"play__play_deg": args.play_deg}
    if args.hand_speed is not None:
        overrides["hand_speed_mps"] = args.hand_speed
    est_overrides = None if args.keyframe_travel is None else {"keyframe_travel_m": args.keyframe_travel}
    replans = args.replan_at
    hand_speed = args.hand_speed if args.hand_speed is not None else scenario.hand_speed_mps
    out = {"bench": "servo", "estimator": "fused", "world": "sim", "scenario": scenario.name,
           "play_deg": scenario.play.play_deg, "hand_speed_mps": hand_speed, "modes": list(modes),
           "hook_replans": list(final_replans(scenario.waypoints) if replans is None else replans)}
    plan_args = {"bench": "servo", "estimator": "fused", "scenario": args.scenario, "object": args.object,
                 "trials": args.trials, "seed": args.seed, "modes": list(modes), "scenario_overrides": overrides,
                 "estimator_overrides": est_overrides, "replan_at": None if replans is None else list(replans)}
    trials = [Trial(f"fused/seed{args.seed + i}", fused_trial,
                    {"scenario": args.scenario, "seed": args.seed + i, "obj": args.object, "modes": modes,
                     "scenario_overrides": overrides or None, "estimator_overrides": est_overrides,
                     "hook_replans": replans}, args.seed + i) for i in range(args.trials)]
    plan = [(t.key, "fused") for t in trials]
    result = sweep_from_args(args, trials, plan_args, desc="servo fused",
                             document=lambda outcomes: {**out, "partial": _per_group(plan, outcomes)})
    done = _per_group(plan, result.outcomes).get("fused", [])
    summary = summarize(done) if done else {"median_mm": None, "max_mm": None, "trials": 0}
    out["methods"] = {"fused": summary}
    out["failures"] = [{"key": o.key, "seed": o.seed, "cause": o.cause} for o in result.failures]
    print(f"Servo final contact error (fused, sim world, scenario {scenario.name}, play {scenario.play.play_deg}°, "
          f"hand {hand_speed} m/s, ±{scenario.goal_error.random_max_m * 100:.0f} cm initial goal error)\n")
    print(markdown_table(["estimator", "median mm", "max mm", "trials", *SPLIT_HEADERS, "target"],
                         [["fused", summary["median_mm"], summary["max_mm"], summary["trials"], *_split(summary),
                           "≤ 1 mm, max ≤ 3 mm"]]))
    print("\n".join([*result.failure_lines(), result.describe()]))
    if args.json:
        write_document(args.json, final_document(result, out, plan_args, len(trials)))
    return 0
