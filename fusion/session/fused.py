"""The fused sim session: approach with the fused servo, touch, estimate, score, record.

``run_fused_session(trial, options)`` builds a ``SimWorld`` for a ``SimTrial``, wraps it so that every
record the servo advances through also reaches the ``Pipeline`` (and the log), drives it with
``run_servo`` whose goal comes from the fused object pose and the object's default contact point once
vision is trusted (the POE correction before that), touches, and returns the final estimates of
``vision``, ``sequential`` and ``fused`` with their errors against the ground truth in the world and
contact frames, and the play floor.

The pipeline runs the frontends ``options.settings.frontends`` chooses and drives the servo. Each choice in
``options.compare`` gets a pipeline of its own that watches the same records (the same approach and
touch, so the frontends are compared on equal data) and is scored the same way: ``by_frontends`` holds
every choice's scores and diagnostics, the driving one's first.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vtloc.frontends.core.errors import SafetyError
from vtloc.frontends.core.poses import make_pose, skew
from vtloc.frontends.core.rig import load_rig
from vtloc.frontends.objects.library import contact_point
from vtloc.fusion.estimator.config import load_estimator_config
from vtloc.fusion.eval.metrics import pose_error_mm_deg, score_estimates
from vtloc.fusion.log.writer import LogWriter, object_metadata
from vtloc.fusion.pipeline.frontend_choice import FrontendChoice
from vtloc.fusion.pipeline.pipeline import Pipeline
from vtloc.fusion.pipeline.settings import PipelineSettings
from vtloc.fusion.robot.safety import check_target
from vtloc.fusion.session.profile import SessionProfile
from vtloc.fusion.session.recording import RecordingSink, Track
from vtloc.fusion.session.servo import (
    Correction,
    OracleTarget,
    POECorrector,
    ServoSchedule,
    final_replans,
    late_replan_move,
    run_servo,
)
from vtloc.sim.world.scenario import load_scenario
from vtloc.sim.world.world import SimWorld

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SimTrial:
    """Which simulated approach: the object, the scenario (and overrides of its keys), seed and placement."""

    object_name: str = "box_cutter"
    scenario: str = "paper"
    seed: int = 0
    placement_index: int = 0
    scenario_overrides: dict[str, Any] | None = None
    contact_name: str | None = None          # a named contact or x,y mm (``library.contact_point``; default: its own)
    rig_name: str = "ur5e_collocated"


@dataclass(frozen=True)
class FusedOptions:
    """How to run a trial: the estimator's overrides, the pipeline's settings, the modes, servo and touch.

    ``hook_replans``: waypoints after the last correction window where the fused goal alone replans;
    None: vtloc's schedule (``servo.final_replans``); (): the paper's.
    """

    estimator_overrides: dict[str, Any] | None = None
    settings: PipelineSettings | None = None
    modes: tuple[str, ...] | None = None
    servo: bool = True
    touch: bool = True
    hook_replans: tuple[int, ...] | None = None
    color_encoding: str = "jpeg"
    compare: tuple[FrontendChoice, ...] = ()     # more frontend choices, each watching the same records

    @classmethod
    def from_profile(cls, profile: SessionProfile, **changes) -> FusedOptions:
        return cls(**{"estimator_overrides": dict(profile.estimator), "settings": profile.pipeline, **changes})


@dataclass
class FusedSessionResult:
    object: str
    scenario: str
    seed: int
    placement_index: int
    final: dict                      # mode -> Estimate
    scores: dict                     # metrics.score_estimates
    servo: dict
    diagnostics: dict
    track: Track
    truth_world_T_obj: np.ndarray | None
    wall_s: float = 0.0
    log_path: str | None = None
    pipeline: Pipeline | None = None
    # the fused estimator's self-calibration ("estimate") and, in a sim cell, what was wrong ("truth")
    calibration: dict | None = None
    # per frontend choice (``FrontendChoice.name``), the driving one first: scores, diagnostics, final, calibration
    by_frontends: dict = dataclasses.field(default_factory=dict)


class FeedingWorld:
    """A world proxy for ``run_servo``: the records of ``advance``/``touch`` also go to a sink."""

    def __init__(self, world, sink):
        object.__setattr__(self, "_world", world)
        object.__setattr__(self, "_sink", sink)

    def advance(self, to_waypoint: int):
        records = self._world.advance(to_waypoint)
        for r in records:
            self._sink(r)
        return records

    def touch(self):
        records = self._world.touch()
        for r in records:
            self._sink(r)
        return records

    def __getattr__(self, name):
        return getattr(self._world, name)

    def __setattr__(self, name, value):
        setattr(self._world, name, value)


def contact_world_and_cov(world_T_obj: np.ndarray, cov: np.ndarray, contact_obj: np.ndarray):
    """The contact point in the world and its 3×3 covariance (right tangent [ω, v] of ``world_T_obj``)."""
    R = world_T_obj[:3, :3]
    J = R @ np.hstack([-skew(contact_obj), np.eye(3)])
    return (world_T_obj @ np.r_[contact_obj, 1.0])[:3], J @ cov @ J.T


class FusedGoal:
    """The goal hook and a corrector that skips the POE correction once the fused pose is trusted."""

    def __init__(self, pipeline: Pipeline, contact_obj, poe_corrector):
        self.pipeline = pipeline
        self.contact_obj = np.asarray(contact_obj, dtype=np.float64)
        self.poe = poe_corrector
        self.choices: list[dict] = []

    def _fused(self):
        est = self.pipeline.latest("fused")
        if est is None or not est.constrained or not self.pipeline.screen.trusted:
            return None
        return contact_world_and_cov(est.world_T_obj, est.cov, self.contact_obj)

    def correct(self, window, goal):
        if self._fused() is not None:
            return Correction(window.last, goal, goal, np.zeros(3), None, {"skipped": "fused pose trusted"})
        return self.poe.correct(window, goal)

    def __call__(self, waypoint: int, poe_goal, cov_xy, window):
        poe_goal = np.asarray(poe_goal, dtype=np.float64)
        fused = self._fused()
        if fused is not None and window is None:
            # a late replan (no window: ``poe_goal`` is the current goal) refines; a jump is refused
            move, refused = late_replan_move(poe_goal, fused[0])
            if refused:
                self.choices.append({"waypoint": waypoint, "source": "kept", "goal": poe_goal.tolist(),
                                     "refused_move_mm": 1e3 * move})
                return poe_goal
        if fused is not None:
            point, cov = fused
            goal = np.r_[point[:2], poe_goal[2]]       # keep the planned height: the touch finds the surface
            refused = _outside_workspace(goal, self.pipeline.rig.safety)
            if refused:   # an estimate gone wrong must not steer the arm away (as a driver would refuse it)
                log.warning("fused goal refused: %s; keeping %s", refused, np.round(poe_goal, 4).tolist())
                self.choices.append({"waypoint": waypoint, "source": "kept", "goal": poe_goal.tolist(),
                                     "refused": refused})
                return poe_goal
            if cov_xy is None or np.trace(cov[:2, :2]) <= np.trace(cov_xy):
                self.choices.append({"waypoint": waypoint, "source": "fused", "goal": goal.tolist(),
                                     "poe_goal": poe_goal.tolist(),
                                     "sigma_xy_mm": (1e3 * np.sqrt(np.diag(cov[:2, :2]))).tolist()})
                return goal
        self.choices.append({"waypoint": waypoint, "source": "poe", "goal": poe_goal.tolist()})
        return poe_goal


def symmetric_targets(symmetry, world_T_obj: np.ndarray, contact_obj: np.ndarray) -> np.ndarray:
    """The contact point and its twins under the object's upright symmetries (N×3, world frame): a
    servo that lands the gel on a twin touched a place that looks and feels the same (continuous axes
    are sampled every 5°)."""
    turns = [G for G in symmetry.rotations if G[2, 2] > 0.5]
    if symmetry.continuous_axis is not None:
        from vtloc.frontends.objects.symmetry import axis_rotation

        spin = [axis_rotation(symmetry.continuous_axis, a) for a in np.radians(np.arange(0.0, 360.0, 5.0))]
        turns = [G @ R for G in turns for R in spin if (G @ R)[2, 2] > 0.5]
    points = [(world_T_obj @ symmetry.transform(G) @ np.r_[contact_obj, 1.0])[:3] for G in turns]
    return np.array(points)


def _outside_workspace(goal: np.ndarray, limits) -> str:
    """Why a goal position lies outside the rig's workspace box ('' if it does not)."""
    try:
        check_target(make_pose(None, goal), limits)
    except SafetyError as exc:
        return str(exc)
    return ""


def run_fused_session(trial: SimTrial = SimTrial(), options: FusedOptions = FusedOptions(), *,
                      out: str | Path | None = None, progress: bool = False, on_record=None) -> FusedSessionResult:
    """One closed-loop fused approach and touch (``options.touch=False``: approach only); records to ``out``."""
    t0 = time.perf_counter()
    scen = load_scenario(trial.scenario)
    if trial.scenario_overrides:
        scen = scen.with_overrides(**trial.scenario_overrides)
    rig = load_rig(trial.rig_name)
    est_cfg = load_estimator_config()
    # the estimator's play matches the scenario's (a small floor: zero play would make singular priors)
    est_cfg = dataclasses.replace(est_cfg, play_deg=max(scen.play.play_deg, 0.01),
                                  **(options.estimator_overrides or {}))
    with SimWorld(scen, rig, trial.object_name, seed=trial.seed, placement_index=trial.placement_index) as world:
        rig = world.rig   # what the run records: the nominal rig with the calibration uncertainty it claims
        model = world.object
        settings = options.settings or PipelineSettings()
        modes = {} if options.modes is None else {"modes": tuple(options.modes)}
        pipeline = Pipeline(rig, model, est_cfg, settings=settings, **modes)
        watchers = [Pipeline(rig, model, est_cfg, settings=dataclasses.replace(settings, frontends=choice), **modes)
                    for choice in options.compare if choice != settings.frontends]
        writer = None
        if out is not None:
            metadata = {"object": object_metadata(model.config.name, getattr(model, "source_path", None)),
                        **world.metadata()}
            metadata["vtloc_session"] = {"estimator_config": json.dumps(dataclasses.asdict(est_cfg)),
                                         "pipeline_settings": json.dumps(dataclasses.asdict(pipeline.settings))}
            writer = LogWriter(out, rig=rig, metadata=metadata, color_encoding=options.color_encoding,
                               flush_interval_s=math.inf, background_flush=False)
        try:
            sink = RecordingSink(pipeline, writer, on_record=on_record)
            fed = FeedingWorld(world, _Watched(sink, watchers))
            contact_obj, _ = contact_point(model, trial.contact_name)
            target = (world.world_T_obj @ np.r_[contact_obj, 1.0])[:3]
            # The POE goal is only the fallback until vision is trusted: one registration per cm keeps it
            # a third of the cost (the benchmarks of the fused session were measured so).
            goal = FusedGoal(pipeline, contact_obj, POECorrector(rig, "improved", OracleTarget(target),
                                                                 improved_stride=3))
            bar = _progress(progress, scen.waypoints)
            servo_info: dict = {"enabled": options.servo}
            if options.servo:
                n = scen.waypoints
                hook_replans = final_replans(n) if options.hook_replans is None else options.hook_replans
                schedule = ServoSchedule(windows=((round(0.2 * n), round(0.4 * n)), (round(0.6 * n), round(0.8 * n))),
                                         final_waypoint=n, hook_replans=tuple(hook_replans))
                result = run_servo(fed, goal, schedule, goal_hook=goal)
                twins = symmetric_targets(model.symmetry, world.world_T_obj, contact_obj)
                final_xy = result.final_position[:2]
                twin_mm = 1e3 * float(np.min(np.linalg.norm(twins[:, :2] - final_xy, axis=1)))
                servo_info.update(final_xy_error_mm=twin_mm,
                                  final_xy_error_mm_raw=1e3 * result.final_error_m, goal_choices=goal.choices,
                                  initial_goal=world.initial_goal.tolist(), target=target.tolist(),
                                  final_position=result.final_position.tolist(),
                                  final_fk_position=world.motion.current_fk[:3, 3].tolist())
            else:
                for k in range(1, scen.waypoints + 1):
                    fed.advance(k)
                    bar.update(1)
            bar.close()
            if options.touch:
                fed.touch()
            final = pipeline.finish()
            watched_finals = [w.finish() for w in watchers]
            if pipeline.steps:
                sink.on_step(pipeline.steps[-1])
            if writer is not None and pipeline.steps:
                _write_final(writer, pipeline, final, model)
        finally:
            if writer is not None:
                writer.close()
        by_frontends = {}
        for p, f in ((pipeline, final), *zip(watchers, watched_finals)):
            fused = p.estimators.get("fused")
            by_frontends[p.choice.name] = {
                "scores": _scores(p, f, sink.truth, rig, model, world.true_rig.hand_T_gel_matrix()),
                "diagnostics": p.diagnostics(), "final": f,
                "calibration": {"estimate": fused.calibration() if fused is not None else None,
                                "truth": world.cell.truth(rig)}}
        driving = by_frontends[pipeline.choice.name]
        gt, _ = sink.truth.at(None)
        return FusedSessionResult(model.config.name, scen.name, int(trial.seed), trial.placement_index, final,
                                  driving["scores"], servo_info, driving["diagnostics"], sink.track,
                                  None if gt is None else gt.world_T_obj, time.perf_counter() - t0,
                                  None if out is None else str(out), pipeline, driving["calibration"], by_frontends)


class _Watched:
    """The session's sink, then every watching pipeline, for each record."""

    def __init__(self, sink, watchers: list[Pipeline]):
        self.sink, self.watchers = sink, watchers

    def __call__(self, record) -> None:
        self.sink(record)
        for w in self.watchers:
            w.consume(record)


def _scores(pipeline: Pipeline, final: dict, truth, rig, model, true_hand_T_gel: np.ndarray) -> dict:
    """A pipeline's final estimates against the truth (``metrics.score_estimates``), and the paper's vision
    alone (the sequential touch's prior, scored like a mode; the paper reported ±1.5 cm) where it ran."""
    scores = score_estimates(final, pipeline.estimators, truth, rig.hand_T_gel_matrix(), model.symmetry,
                             gel_distance_m=rig.gelsight.gel_distance_m, true_hand_T_gel=true_hand_T_gel)
    if scores:
        scores["symmetry"] = model.symmetry.name
    paper = pipeline.paper_vision.result if pipeline.paper_vision is not None else None
    if scores and paper is not None and paper.world_T_obj is not None:
        scores["paper_vision"] = pose_error_mm_deg(paper.world_T_obj, truth.at(paper.stamp_ns)[0].world_T_obj,
                                                   model.symmetry).as_dict()
    return scores


def _write_final(writer, pipeline: Pipeline, final: dict, model) -> None:
    stamp = pipeline.steps[-1].stamp_ns
    fused = final.get("fused") or next(iter(final.values()))
    summary = {m: {"world_T_obj": e.world_T_obj.tolist(), "constrained": bool(e.constrained), "solver": e.solver}
               for m, e in final.items()}
    writer.write_estimate(stamp + 1, fused.world_T_obj, fused.cov, {"final": True, "modes": summary})
    writer.write_mesh(stamp + 1, model.visual_mesh.vertices, model.visual_mesh.faces, fused.world_T_obj)


def _progress(enabled: bool, total: int):
    from tqdm import tqdm

    return tqdm(total=total, desc="fused approach", unit="wp", disable=None if enabled else True, leave=False)


