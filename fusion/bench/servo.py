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


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from vtloc.frontends.core.rig import load_rig
    from vtloc.fusion.bench.servo_fused import summarize
    from vtloc.fusion.eval.report import markdown_table, write_json
    from vtloc.sim.world.scenario import load_scenario

    if args.trials < 1:
        print("vtloc bench servo: --trials must be at least 1", file=sys.stderr)
        return 2
    if args.paper_max_scale is not None and 0 < args.paper_max_scale <= 1:
        print(f"vtloc bench servo: --paper-max-scale must be above 1 (or 0: off), got {args.paper_max_scale}",
              file=sys.stderr)
        return 2
    scenario = load_scenario(args.scenario)
    if args.play_deg is not None:
        import dataclasses

        scenario = scenario.with_overrides(play=dataclasses.replace(scenario.play, play_deg=args.play_deg))
    if args.estimator == "fused":
        return run_fused(args, scenario)
    from vtloc.fusion.session.servo import IMPROVED_STRIDE, PAPER_MAX_SCALE, PAPER_SPAN_M

    rig = load_rig()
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
    rows = []
    for method in methods:
        trials = [run_trial(args.world, scenario, rig, args.object, method, args.seed + i, **options)
                  for i in tqdm(range(args.trials), desc=f"servo {method}", file=sys.stderr)]
        summary = summarize(trials)
        out["methods"][method] = summary
        rows.append([f"{args.estimator}/{method}", summary["median_mm"], summary["max_mm"], len(trials),
                     *_split(summary), "≤ 5 mm"])
    print(f"Servo final contact error ({args.world} world, scenario {scenario.name}, "
          f"play {scenario.play.play_deg}°, ±{scenario.goal_error.random_max_m * 100:.0f} cm initial goal error)\n")
    print(markdown_table(["estimator", "median mm", "max mm", "trials", *SPLIT_HEADERS, "paper"], rows))
    if args.json:
        write_json(args.json, out)
    return 0


def run_fused(args: argparse.Namespace, scenario) -> int:
    """``--estimator fused``: seeded fused sessions (sim world only), the same figures and JSON keys."""
    from tqdm import tqdm

    from vtloc.fusion.bench.servo_fused import run_fused_trial, summarize
    from vtloc.fusion.eval.report import markdown_table, write_json
    from vtloc.fusion.session.servo import final_replans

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
    trials = []
    bar = tqdm(range(args.trials), desc="servo fused", file=sys.stderr)
    for i in bar:
        trials.append(run_fused_trial(args.scenario, args.seed + i, obj=args.object, modes=modes,
                                      scenario_overrides=overrides or None, estimator_overrides=est_overrides,
                                      hook_replans=replans))
        bar.set_postfix(last_mm=trials[-1]["final_error_mm"])
    summary = summarize(trials)
    hand_speed = args.hand_speed if args.hand_speed is not None else scenario.hand_speed_mps
    out = {"bench": "servo", "estimator": "fused", "world": "sim", "scenario": scenario.name,
           "play_deg": scenario.play.play_deg, "hand_speed_mps": hand_speed, "modes": list(modes),
           "hook_replans": list(final_replans(scenario.waypoints) if replans is None else replans),
           "methods": {"fused": summary}}
    print(f"Servo final contact error (fused, sim world, scenario {scenario.name}, play {scenario.play.play_deg}°, "
          f"hand {hand_speed} m/s, ±{scenario.goal_error.random_max_m * 100:.0f} cm initial goal error)\n")
    print(markdown_table(["estimator", "median mm", "max mm", "trials", *SPLIT_HEADERS, "target"],
                         [["fused", summary["median_mm"], summary["max_mm"], summary["trials"], *_split(summary),
                           "≤ 1 mm, max ≤ 3 mm"]]))
    if args.json:
        write_json(args.json, out)
    return 0
