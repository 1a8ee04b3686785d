"""Fused-servo trials for ``vtloc bench servo --estimator fused``.

One trial is one ``run_fused_session`` of the scenario with the trial's seed, so the initial goal error is
the same draw as the POE bench's (``SimWorld`` draws it from the seed). The goal comes from the fused
object pose and the object's contact point once vision is trusted, the POE correction before that
(``session.fused.FusedGoal``), replanned at the end of each correction window. The figure is the POE
bench's: the lateral distance between the true TCP at the last waypoint (with the wrist play) and the
true contact point.

What a trial leaves out, honestly, to be cheaper: the touch (the figure is taken before it, as for POE,
so neither the touch nor the paper's tactile aligner can change it), the log, and by default the
``vision``/``sequential`` estimators, which never steer the servo.
"""

from __future__ import annotations

import numpy as np


def run_fused_trial(scenario: str, seed: int, *, obj: str | None = None, modes=("fused",),
                    scenario_overrides: dict | None = None, estimator_overrides: dict | None = None,
                    hook_replans: tuple[int, ...] | None = None) -> dict:
    """One seeded closed-loop fused approach; returns the trial's figures (mm) and the goal choices."""
    from vtloc.fusion.session.fused import FusedOptions, SimTrial, run_fused_session
    from vtloc.sim.world.scenario import load_scenario

    trial = SimTrial(obj or load_scenario(scenario).object, scenario, seed, scenario_overrides=scenario_overrides)
    options = FusedOptions(estimator_overrides=estimator_overrides, modes=tuple(modes), servo=True, touch=False,
                           hook_replans=None if hook_replans is None else tuple(hook_replans))
    result = run_fused_session(trial, options)
    contact_obj = result.pipeline.obj.config.contact_point_m
    return trial_summary(result.servo, seed, result.wall_s, result.final.get("fused"), result.truth_world_T_obj,
                         contact_obj)


def trial_summary(servo: dict, seed: int, wall_s: float, fused=None, truth_world_T_obj=None,
                  contact_obj=None) -> dict:
    """The per-trial JSON: initial and final errors, and where each window's goal landed (mm, x y)."""
    target = np.asarray(servo["target"], dtype=np.float64)
    initial = np.asarray(servo["initial_goal"], dtype=np.float64) - target
    windows = []
    for c in servo.get("goal_choices", []):
        entry = {"waypoint": int(c["waypoint"]), "source": c["source"],
                 "goal_error_mm": _xy_mm(np.asarray(c["goal"]) - target)}
        if "poe_goal" in c:
            entry["poe_goal_error_mm"] = _xy_mm(np.asarray(c["poe_goal"]) - target)
        if "refused_move_mm" in c:
            entry["refused_move_mm"] = round(float(c["refused_move_mm"]), 3)
        if "sigma_xy_mm" in c:
            entry["sigma_xy_mm"] = [round(float(v), 3) for v in c["sigma_xy_mm"]]
        windows.append(entry)
    final = np.asarray(servo["final_position"], dtype=np.float64) - target
    out = {"seed": int(seed), "initial_error_mm": _xy_mm(initial),
           "final_error_mm": round(float(servo["final_xy_error_mm"]), 3),
           "final_error_xy_mm": _xy_mm(final), "windows": windows, "wall_s": round(float(wall_s), 1)}
    if "final_fk_position" in servo:
        # The split of the figure: where the servo sent the hand (the FK goal's error, what it controls) and
        # the wrist play at the last frame (true TCP minus FK), drawn afresh per frame, which nothing can steer.
        fk = np.asarray(servo["final_fk_position"], dtype=np.float64)
        out["goal_error_mm"] = round(float(np.linalg.norm((fk - target)[:2]) * 1000), 3)
        out["play_offset_mm"] = round(float(np.linalg.norm((final - (fk - target))[:2]) * 1000), 3)
    if fused is not None and truth_world_T_obj is not None and fused.constrained:
        out["fused_final_obj_error_mm"] = _xy_mm(fused.world_T_obj[:3, 3] - truth_world_T_obj[:3, 3])
        if contact_obj is not None:   # where the end-of-approach estimate puts the contact point (no replan uses it)
            p = np.r_[np.asarray(contact_obj, dtype=np.float64), 1.0]
            out["fused_final_contact_error_mm"] = _xy_mm((fused.world_T_obj @ p - truth_world_T_obj @ p)[:3])
    return out


def summarize(trials: list[dict]) -> dict:
    """The bench's keys over trials: ``median_mm``, ``max_mm``, ``trials`` and the per-trial entries."""
    errs = np.array([t["final_error_mm"] for t in trials], dtype=np.float64)
    if errs.size == 0:
        raise ValueError("no trials to summarize")
    xy = np.array([t.get("final_error_xy_mm", [np.nan, np.nan]) for t in trials], dtype=np.float64)
    out = {"median_mm": round(float(np.median(errs)), 3), "max_mm": round(float(errs.max()), 3),
           "trials": int(errs.size), "mean_error_xy_mm": np.round(np.mean(xy, axis=0), 3).tolist()}
    for key in ("goal_error_mm", "play_offset_mm"):
        v = np.array([t[key] for t in trials if key in t], dtype=np.float64)
        if v.size:
            out[f"{key.removesuffix('_mm')}_median_mm"] = round(float(np.median(v)), 3)
            out[f"{key.removesuffix('_mm')}_max_mm"] = round(float(v.max()), 3)
    out["per_trial"] = trials
    return out


def _xy_mm(v) -> list[float]:
    return (np.asarray(v, dtype=np.float64)[:2] * 1000).round(3).tolist()
