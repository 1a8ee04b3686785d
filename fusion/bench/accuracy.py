"""``vtloc bench accuracy``: vision, sequential and fused against the truth.

The paper's protocol: each procedural object, 3 placements × 3 repeats, approaching from 1 m with the
fused servo, touching a contact point (the default one; with ``--random-contacts`` one drawn among the
object's named contacts, featureless ones included, as in the paper's Table II). Errors in the world
frame (``world_T_obj``) and in the contact frame (the object seen from the GelSight at contact). The play
floor is the GelSight's displacement/rotation caused by the wrist play at contact, from the same trials.

The default is reduced (one object, one placement, one repeat: 25–60 s per trial on a 2-core machine,
with all three modes); ``--full`` runs the whole protocol. Each trial uses the demo's decimation. A trial
is a pure function of its plan entry (``accuracy_trial``: object, placement, seed and the contact drawn
for it when the plan is made), so ``--workers N`` runs them as Ray tasks with the same results, and
``--json`` is rewritten as each finishes (``--resume`` skips those an interrupted run kept).

JSON per mode: ``median_trans_mm``, ``median_rot_deg``, ``p95_trans_mm``, ``worst_trans_mm`` (world),
``contact_median_trans_mm``, ``contact_median_rot_deg`` (the contact frame: the object's origin seen from
the gel, and the turn), ``touch_point_median_mm`` (where on the object the touch landed: the gel surface's
centre in object coordinates), ``std_axis_mm`` (per-axis std, Table I),
best/worst trials; once: ``play_floor_trans_mm``, ``play_floor_rot_deg`` (medians), and over
featureless-touch trials ``worst_excess_over_vision_mm`` (fused minus vision, world frame; None if none)
and ``sequential_worst_excess_over_vision_mm`` (the paper's failure; ``..._over_paper_vision_mm``: over the
sequential touch's own prior, what the touch added); ``paper_vision_median_trans_mm`` and
``paper_vision_median_rot_deg``: the paper's edge pose alone, the prior of the sequential touch, over the
``paper_vision_trials`` where it passed its own gate. In every scenario also (``bench.cell``):
``nees_median`` per mode, ``touch_accept_rate``, and the self-calibration against the truth a sim cell
(``--scenario cell`` or ``cell_hard``) got wrong. ``--ablate`` runs the plan once per error source of
the scenario's ``cell`` block alone, then with all of them, and draws ``--plot`` (a PNG).
"""

from __future__ import annotations

import argparse
import logging

import numpy as np

from vtloc.frontends.core.errors import ConfigError
from vtloc.fusion.bench.cell import cell_summary, trial_cell_figures, write_ablation_png
from vtloc.fusion.sweep.options import add_sweep_arguments

log = logging.getLogger(__name__)

MODES = ("vision", "sequential", "fused")
FEATURELESS = ("flat", "repetitive")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--objects", nargs="*", default=None, help="objects (default: box_cutter; --full: all)")
    parser.add_argument("--placements", type=int, default=None, help="placements per object (default 1; full 3)")
    parser.add_argument("--repeats", type=int, default=None, help="seeded repeats per placement (default 1; full 3)")
    parser.add_argument("--full", action="store_true", help="the paper's protocol: all objects, 3 x 3")
    parser.add_argument("--random-contacts", action="store_true", help="touch a random named contact per trial")
    parser.add_argument("--scenario", default="paper", help="scenario name or YAML (cell, cell_hard: a real cell)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--ablate", action="store_true",
                        help="each of the scenario's cell error sources alone, then all together")
    parser.add_argument("--plot", default=None, metavar="PNG", help="with --ablate: the error against the source")
    parser.add_argument("--json", default=None, help="write the figures as JSON to PATH ('-' = stdout)")
    add_sweep_arguments(parser)


def _plan(args) -> list[tuple[str, int, int]]:
    from vtloc.frontends.objects.library import list_objects

    objects = args.objects or (list_objects() if args.full else ["box_cutter"])
    placements = args.placements or (3 if args.full else 1)
    repeats = args.repeats or (3 if args.full else 1)
    # every trial its own seed, so that each draws its own play, noise and goal error: with one seed per
    # repeat, all objects shared the same plays and the play floor was a handful of draws
    plan = [(o, p) for o in objects for p in range(placements) for _ in range(repeats)]
    return [(o, p, args.seed + i) for i, (o, p) in enumerate(plan)]


def _mode_figures(trials: list[dict], mode: str) -> dict:
    world = [t["scores"]["modes"][mode]["world"] for t in trials if mode in t["scores"].get("modes", {})]
    contact = [t["scores"]["modes"][mode]["contact"] for t in trials
               if mode in t["scores"].get("modes", {}) and t["scores"]["modes"][mode]["contact"]]
    touch = [t["scores"]["modes"][mode]["touch_point_mm"] for t in trials
             if t["scores"].get("modes", {}).get(mode, {}).get("touch_point_mm") is not None]
    if not world:
        return {"trials": 0}
    tr = np.array([w["trans_mm"] for w in world])
    rot = np.array([w["rot_deg"] for w in world])
    axes = np.array([w["per_axis_mm"] for w in world])
    order = np.argsort(tr)
    return {
        "trials": len(world),
        "median_trans_mm": float(np.median(tr)), "median_rot_deg": float(np.median(rot)),
        "p95_trans_mm": float(np.percentile(tr, 95)), "worst_trans_mm": float(tr.max()),
        "contact_median_trans_mm": float(np.median([c["trans_mm"] for c in contact])) if contact else None,
        "contact_median_rot_deg": float(np.median([c["rot_deg"] for c in contact])) if contact else None,
        "touch_point_median_mm": float(np.median(touch)) if touch else None,
        "std_axis_mm": axes.std(axis=0).tolist() if len(axes) > 1 else None,
        "best": trials_id(trials, world, order[0]), "worst": trials_id(trials, world, order[-1]),
    }


def _fmt(value) -> str:
    return "n/a" if value is None else f"{value:.2f}"


def trials_id(trials, world, i) -> dict:
    t = [t for t in trials if t["scores"].get("modes")][int(i)]
    return {"object": t["object"], "placement": t["placement"], "seed": t["seed"], "contact": t["contact"],
            "trans_mm": world[int(i)]["trans_mm"]}


def _world_mm(trial: dict, mode: str) -> float | None:
    """A mode's world-frame error in a trial (``paper_vision``: the sequential touch's prior)."""
    scores = trial["scores"]
    if mode == "paper_vision":
        return scores["paper_vision"]["trans_mm"] if "paper_vision" in scores else None
    entry = scores["modes"].get(mode)
    return None if entry is None else entry["world"]["trans_mm"]


def _worst_excess(trials: list[dict], mode: str, base: str) -> float | None:
    """The largest ``mode`` minus ``base`` world-frame error over ``trials`` (None if none has both)."""
    pairs = [(_world_mm(t, mode), _world_mm(t, base)) for t in trials]
    excess = [a - b for a, b in pairs if a is not None and b is not None]
    return float(max(excess)) if excess else None


def summarize(trials: list[dict]) -> dict:
    """The bench's figures from its trials (those that failed or hold no scores are left out)."""
    ok = [t for t in trials if t["scores"].get("modes")]
    out: dict = {m: _mode_figures(ok, m) for m in MODES}
    floors = [t["scores"]["play_floor"] for t in ok if "play_floor" in t["scores"]]
    out["play_floor_trans_mm"] = float(np.median([f["trans_mm"] for f in floors])) if floors else None
    out["play_floor_rot_deg"] = float(np.median([f["rot_deg"] for f in floors])) if floors else None
    featureless = [t for t in ok if t["kind"] in FEATURELESS]
    out["worst_excess_over_vision_mm"] = _worst_excess(featureless, "fused", "vision")
    # the paper's failure: its sequential touch moving the pose away from vision (paper: 42 mm worse) ...
    out["sequential_worst_excess_over_vision_mm"] = _worst_excess(featureless, "sequential", "vision")
    # ... and what its touch added to its own vision's error (the paper: 3-4 cm re-introduced)
    out["sequential_worst_excess_over_paper_vision_mm"] = _worst_excess(featureless, "sequential", "paper_vision")
    paper = [t["scores"]["paper_vision"] for t in ok if "paper_vision" in t["scores"]]
    out["paper_vision_median_trans_mm"] = float(np.median([p["trans_mm"] for p in paper])) if paper else None
    out["paper_vision_median_rot_deg"] = float(np.median([p["rot_deg"] for p in paper])) if paper else None
    out["paper_vision_trials"] = len(paper)   # in the others its edge pose failed: vtloc's vision was the prior
    out.update(cell_summary(ok, MODES))
    return out


def plan_trials(args, scenario_overrides: dict | None = None) -> list[dict]:
    """Every trial's arguments for ``accuracy_trial``, the random contacts drawn here in plan order
    (``scenario_overrides`` go on top of the demo profile's: the ablation's one error source)."""
    import random

    from vtloc.frontends.objects.library import load_object

    rng = random.Random(args.seed)
    plan = []
    for obj, placement, seed in _plan(args):
        config = load_object(obj).config
        contact = rng.choice(config.contacts) if (args.random_contacts and config.contacts) else None
        kind = contact.kind if contact else (config.contacts[0].kind if config.contacts else "textured")
        plan.append({"object_name": obj, "placement": placement, "seed": seed, "scenario": args.scenario,
                     "contact": contact.name if contact else None, "kind": kind,
                     "scenario_overrides": scenario_overrides})
    return plan


def accuracy_trial(object_name: str, placement: int, seed: int, scenario: str, contact: str | None,
                   kind: str, scenario_overrides: dict | None = None) -> dict:
    """One fused session of the demo's profile: the trial's scores, servo and real-cell figures."""
    import dataclasses

    from vtloc.fusion.session.fused import FusedOptions, SimTrial, run_fused_session
    from vtloc.fusion.session.profile import load_session_profile

    profile = load_session_profile("demo")
    # the gate is also asked about wrong copies of each touch (a tooth off, a bad alignment)
    probing = dataclasses.replace(profile.pipeline, probe_wrong_touches=True)
    trial = SimTrial(object_name, scenario, seed, placement,
                     {**profile.scenario_overrides, **(scenario_overrides or {})}, contact_name=contact)
    r = run_fused_session(trial, FusedOptions.from_profile(profile, settings=probing))
    return {"object": object_name, "placement": placement, "seed": seed, "scores": r.scores,
            "contact": contact or "default", "kind": kind,
            "servo": {k: v for k, v in r.servo.items() if k != "goal_choices"},
            "cell": trial_cell_figures(r.scores, r.diagnostics, r.calibration)}


def trial_records(plan: list[dict], outcomes) -> list[dict]:
    """The JSON's ``trials``: each finished trial's result, or for a failed one its cause, in plan order."""
    by_key = {o.key: o for o in outcomes}
    out = []
    for spec in plan:
        o = by_key.get(trial_key(spec))
        if o is None:
            continue
        out.append(o.result if o.ok else {"object": spec["object_name"], "placement": spec["placement"],
                                          "seed": spec["seed"], "error": o.cause, "scores": {}, "contact": None,
                                          "kind": None})
    return out


def trial_key(spec: dict) -> str:
    return f"{spec['object_name']}/placement{spec['placement']}/seed{spec['seed']}"


def plan_arguments(args) -> dict:
    """What shapes the plan and its results (a resumed run must match them)."""
    return {"bench": "accuracy", "objects": args.objects, "placements": args.placements, "repeats": args.repeats,
            "full": bool(args.full), "random_contacts": bool(args.random_contacts), "scenario": args.scenario,
            "seed": args.seed}


def _sweep(args, plan: list[dict], desc: str, streamed: bool):
    from vtloc.fusion.sweep.engine import Trial
    from vtloc.fusion.sweep.options import sweep_from_args

    trials = [Trial(trial_key(spec), accuracy_trial, spec, spec["seed"]) for spec in plan]
    if not streamed:   # the ablation's runs share one plan's keys: only its final document is written
        args = argparse.Namespace(**{**vars(args), "json": None, "resume": False})
    return sweep_from_args(args, trials, plan_arguments(args), desc=desc,
                           document=lambda outcomes: {"trials": trial_records(plan, outcomes)})


def _ablation(args) -> dict:
    """The plan once per error source of the scenario's cell block alone, then with every source."""
    import dataclasses

    from vtloc.sim.world.scenario import load_scenario

    cell = load_scenario(args.scenario).cell
    runs: dict = {}
    for source in (*cell.active(), "all"):
        only = cell if source == "all" else cell.only(source)
        overrides = {"cell__" + f.name: getattr(only, f.name) for f in dataclasses.fields(only)}
        plan = plan_trials(args, overrides)
        result = _sweep(args, plan, f"ablate {source}", streamed=False)
        trials = trial_records(plan, result.outcomes)
        runs[source] = {"summary": summarize(trials), "trials": trials}
    return runs


def _print_summary(out: dict) -> None:
    from vtloc.fusion.eval.report import markdown_table

    columns = ("median_trans_mm", "median_rot_deg", "p95_trans_mm", "worst_trans_mm", "contact_median_trans_mm",
               "contact_median_rot_deg", "touch_point_median_mm")
    rows = [[m, out[m].get("trials", 0), *(_fmt(out[m].get(k)) for k in columns), _fmt(out["nees_median"].get(m))]
            for m in MODES]
    print(markdown_table(["mode", "trials", "median mm", "median deg", "p95 mm", "worst mm", "contact mm",
                          "contact deg", "touch point mm", "NEES median"], rows))
    print(f"play floor: {_fmt(out['play_floor_trans_mm'])} mm, {_fmt(out['play_floor_rot_deg'])} deg; "
          f"worst excess over vision (featureless touches): fused {_fmt(out['worst_excess_over_vision_mm'])} mm, "
          f"sequential {_fmt(out['sequential_worst_excess_over_vision_mm'])} mm (over the paper's own vision "
          f"{_fmt(out['sequential_worst_excess_over_paper_vision_mm'])} mm); the paper's vision alone "
          f"(sequential's prior): {_fmt(out['paper_vision_median_trans_mm'])} mm, "
          f"{_fmt(out['paper_vision_median_rot_deg'])} deg median over {out['paper_vision_trials']} of "
          f"{out['fused'].get('trials', 0)} trials (in the others it failed)")
    rate = out.get("touch_accept_rate")
    wrong = ", ".join(f"{n} {100 * r:.0f} %" for n, r in out.get("wrong_touch_reject_rate", {}).items())
    print(f"fused touch accepted in {'n/a' if rate is None else f'{100 * rate:.0f} %'} of "
          f"{out.get('touches_measured', 0)} measured touches; wrong copies rejected: {wrong or 'n/a'}")
    for name, c in out.get("calibration", {}).items():
        parts = [f"{k} median {_fmt(v['median'])} worst {_fmt(v['worst'])}" for k, v in c.items()]
        print(f"self-calibration, {name}: " + "; ".join(parts))


def run(args: argparse.Namespace) -> int:
    from vtloc.fusion.eval.report import markdown_table, write_json
    from vtloc.fusion.sweep.document import write_document
    from vtloc.fusion.sweep.engine import final_document

    if args.ablate:
        if args.resume:
            raise ConfigError("--resume does not apply to --ablate (its runs are not streamed)")
        runs = _ablation(args)
        rows = [(source, r["summary"]["vision"].get("median_trans_mm"), r["summary"]["fused"].get("median_trans_mm"))
                for source, r in runs.items()]
        if args.json != "-":
            print(markdown_table(["source", "vision median mm", "fused median mm", "fused NEES median"],
                                 [[s, _fmt(v), _fmt(f), _fmt(runs[s]["summary"]["nees_median"].get("fused"))]
                                  for s, v, f in rows]))
        if args.plot:
            write_ablation_png(args.plot, rows, f"bench accuracy --ablate, scenario {args.scenario}")
        if args.json:
            write_json(args.json, {"ablation": runs})
        return 0
    plan = plan_trials(args)
    result = _sweep(args, plan, "accuracy", streamed=True)
    trials = trial_records(plan, result.outcomes)
    out = summarize(trials)
    out["trials"] = trials
    out["failures"] = [{"key": o.key, "seed": o.seed, "cause": o.cause} for o in result.failures]
    if args.json != "-":
        _print_summary(out)
        for line in result.failure_lines():
            print(line)
        print(result.describe())
    if args.json:
        write_document(args.json, final_document(result, out, plan_arguments(args), len(plan)))
    return 0
