"""``vtloc bench servo``: final contact error of the closed-loop approach (DESIGN §5.2, §9).

Seeded trials of the ``paper`` scenario: the planned goal is off by a uniform draw in ±10 cm (x and y),
the hand follows the paper's 100-waypoint schedule with corrections at 40 and 80, and the figure is the
lateral distance between the true TCP at the end (with the wrist play) and the true contact point. The
paper corrected ±10 cm to within 5 mm.

``--estimator poe`` uses the POE loop (``--method paper|improved``, both by default); ``--estimator`` is
a choice so that ``fused`` can be added when the estimator supplies the goal. The goal's pixel comes from
the oracle target observer (a perfect detector in each image; see ``fusion.servo.OracleTarget``).

JSON per method: ``median_mm``, ``max_mm``, ``trials``, plus each trial's error and corrections.
"""

from __future__ import annotations

import argparse
import logging
import sys

import numpy as np

log = logging.getLogger(__name__)

ESTIMATORS = ("poe",)          # "fused" joins when the estimator can supply a goal


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--estimator", choices=ESTIMATORS, default="poe", help="what corrects the goal")
    parser.add_argument("--method", choices=("paper", "improved", "both"), default="both",
                        help="POE form (default: both, measured in the same run)")
    parser.add_argument("--scenario", default="paper", help="scenario name or YAML path (default: paper)")
    parser.add_argument("--world", choices=("sim", "planar"), default="sim",
                        help="sim: the full synthetic world; planar: the exact textured-plane stand-in")
    parser.add_argument("--object", default=None, help="object for the sim world (default: the scenario's)")
    parser.add_argument("--trials", type=int, default=20, help="seeded trials per method (default 20)")
    parser.add_argument("--play-deg", type=float, default=None, help="override the scenario's play_deg")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="write the figures as JSON to PATH ('-' = stdout)")


def make_world(world_kind: str, scenario, rig, obj, seed: int):
    if world_kind == "planar":
        from vtloc.fusion.servo_planar_world import PlanarServoWorld
        from vtloc.sim.scenario import draw_goal_error

        rng = np.random.default_rng(seed)
        target = np.array([scenario.placement.x_m, scenario.placement.y_m, scenario.table.z_m])
        return PlanarServoWorld(scenario, rig, target, draw_goal_error(scenario.goal_error, rng), seed=seed)
    from vtloc.sim.world import SimWorld

    return SimWorld(scenario, rig, obj or scenario.object, seed=seed)


def run_trial(world_kind: str, scenario, rig, obj, method: str, seed: int) -> dict:
    from vtloc.fusion.servo import OracleTarget, POECorrector, run_servo, world_target

    world = make_world(world_kind, scenario, rig, obj, seed)
    try:
        initial_error = np.asarray(world.initial_goal) - world_target(world)
        corrector = POECorrector(rig, method, OracleTarget(world_target(world)), table_z_m=scenario.table.z_m)
        result = run_servo(world, corrector)
    finally:
        if hasattr(world, "close"):
            world.close()
    return {
        "seed": seed,
        "initial_error_mm": (initial_error[:2] * 1000).round(2).tolist(),
        "final_error_mm": round(result.final_error_m * 1000, 3),
        "goal_error_after_mm": [((c.goal_after - result.target)[:2] * 1000).round(2).tolist()
                                for c in result.corrections],
    }


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from vtloc.frontends.rig import load_rig
    from vtloc.fusion.report_io import markdown_table, write_json
    from vtloc.sim.scenario import load_scenario

    if args.trials < 1:
        print("vtloc bench servo: --trials must be at least 1", file=sys.stderr)
        return 2
    scenario = load_scenario(args.scenario)
    if args.play_deg is not None:
        import dataclasses

        scenario = scenario.with_overrides(play=dataclasses.replace(scenario.play, play_deg=args.play_deg))
    rig = load_rig()
    methods = ("paper", "improved") if args.method == "both" else (args.method,)
    out = {"bench": "servo", "estimator": args.estimator, "world": args.world, "scenario": scenario.name,
           "play_deg": scenario.play.play_deg, "methods": {}}
    rows = []
    for method in methods:
        trials = [run_trial(args.world, scenario, rig, args.object, method, args.seed + i)
                  for i in tqdm(range(args.trials), desc=f"servo {method}", file=sys.stderr)]
        errs = np.array([t["final_error_mm"] for t in trials])
        summary = {"median_mm": round(float(np.median(errs)), 3), "max_mm": round(float(errs.max()), 3),
                   "trials": len(trials), "per_trial": trials}
        out["methods"][method] = summary
        rows.append([f"{args.estimator}/{method}", summary["median_mm"], summary["max_mm"], len(trials), "≤ 5 mm"])
    print(f"Servo final contact error ({args.world} world, scenario {scenario.name}, "
          f"play {scenario.play.play_deg}°, ±{scenario.goal_error.random_max_m * 100:.0f} cm initial goal error)\n")
    print(markdown_table(["estimator", "median mm", "max mm", "trials", "paper"], rows))
    if args.json:
        write_json(args.json, out)
    return 0
