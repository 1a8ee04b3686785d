"""The fused sim session (DESIGN §5.2, §8): approach with the fused servo, touch, estimate, score, record.

``run_fused_session`` builds a ``SimWorld``, wraps it so that every record the servo advances through
also reaches the ``Pipeline`` (and the log), drives it with ``run_servo`` whose goal comes from the
fused object pose and the object's default contact point once vision is trusted (the POE correction
before that), touches, and returns the final estimates of ``vision``, ``sequential`` and ``fused`` with
their errors against the ground truth in the world and contact frames, and the play floor.
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vtloc.frontends.core.errors import SafetyError
from vtloc.frontends.core.poses import make_pose, skew
from vtloc.fusion.eval.metrics import TruthTracker, pose_error, score_estimates
from vtloc.fusion.pipeline.pipeline import Pipeline, PipelineSettings
from vtloc.fusion.robot.safety import check_target
from vtloc.fusion.session.servo import final_replans, late_replan_move

log = logging.getLogger(__name__)

# The demo's decimation (measured on the loaded 2-core machine; see the report): keyframes every 1 cm.
DEMO_KEYFRAME_TRAVEL_M = 0.01


@dataclass
class Track:
    """Per update: the stamp, the hand height, and per mode the world error (when truth) and 1σ."""

    stamp_ns: list[int] = field(default_factory=list)
    height_m: list[float] = field(default_factory=list)
    err_mm: dict[str, list[float]] = field(default_factory=dict)
    sigma_mm: dict[str, list[float]] = field(default_factory=dict)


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


class RecordingSink:
    """Every record goes to the log, the truth tracker and the pipeline; estimates go back to the log."""

    def __init__(self, pipeline: Pipeline, writer=None, truth: TruthTracker | None = None, track: Track | None = None,
                 on_record=None):
        self.pipeline, self.writer, self.on_record = pipeline, writer, on_record
        self.truth = truth or TruthTracker()
        self.track = track or Track()
        self._headings_written = 0
        self._fk = None

    def __call__(self, record) -> None:
        if self.writer is not None:
            self.writer.write(record)
        self.truth(record)
        if self.on_record is not None:
            self.on_record(record)
        if hasattr(record, "world_T_hand") and type(record).__name__ == "RobotState":
            self._fk = record.world_T_hand
        step = self.pipeline.consume(record)
        if self.writer is not None:
            for h in self.pipeline.headings[self._headings_written:]:
                if h.valid:
                    self.writer.write_poe(h.stamp1_ns, h.camera_id, h.poe_px)
            self._headings_written = len(self.pipeline.headings)
        if step is not None:
            self.on_step(step)

    def on_step(self, step) -> None:
        fused = step.estimates.get("fused") or next(iter(step.estimates.values()))
        if self.writer is not None and fused.constrained:
            self.writer.write_estimate(step.stamp_ns, fused.world_T_obj, fused.cov,
                                       {"mode": fused.mode, "solver": fused.solver, "constrained": True})
        t = self.track
        t.stamp_ns.append(int(step.stamp_ns))
        t.height_m.append(float(self._fk[2, 3]) if self._fk is not None else float("nan"))
        gt, _ = self.truth.at(step.stamp_ns)
        for mode, est in step.estimates.items():
            ok = est.constrained
            err = 1e3 * float(np.linalg.norm(est.world_T_obj[:3, 3] - gt.world_T_obj[:3, 3])) if (ok and gt) else np.nan
            sig = 1e3 * float(np.sqrt(np.trace(est.cov[3:, 3:]))) if ok else np.nan
            t.err_mm.setdefault(mode, []).append(err)
            t.sigma_mm.setdefault(mode, []).append(sig)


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
        from vtloc.fusion.session.servo import Correction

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


def _outside_workspace(goal: np.ndarray, limits) -> str:
    """Why a goal position lies outside the rig's workspace box ('' if it does not)."""
    try:
        check_target(make_pose(None, goal), limits)
    except SafetyError as exc:
        return str(exc)
    return ""


def run_fused_session(object_name: str = "box_cutter", scenario: str = "paper", seed: int = 0,
                      placement_index: int = 0, out: str | Path | None = None, *,
                      scenario_overrides: dict | None = None, estimator_overrides: dict | None = None,
                      settings: PipelineSettings | None = None, servo: bool = True,
                      progress: bool = False, rig_name: str = "ur5e_collocated",
                      color_encoding: str = "jpeg", touch: bool = True,
                      contact_name: str | None = None, on_record=None,
                      modes: tuple[str, ...] | None = None,
                      hook_replans: tuple[int, ...] | None = None) -> FusedSessionResult:
    """One closed-loop fused approach and touch (``touch=False``: approach only); records to ``out``.

    ``hook_replans``: waypoints after the last correction window where the fused goal alone replans;
    None: vtloc's schedule (``final_replans``); (): the paper's.
    """
    import dataclasses

    from vtloc.frontends.core.rig import load_rig
    from vtloc.fusion.estimator.config import load_estimator_config
    from vtloc.fusion.log.writer import LogWriter, object_metadata
    from vtloc.fusion.session.servo import OracleTarget, POECorrector, ServoSchedule, run_servo
    from vtloc.sim.world.scenario import load_scenario
    from vtloc.sim.world.world import SimWorld

    t0 = time.perf_counter()
    scen = load_scenario(scenario)
    if scenario_overrides:
        scen = scen.with_overrides(**scenario_overrides)
    rig = load_rig(rig_name)
    est_cfg = load_estimator_config()
    # the estimator's play matches the scenario's (a small floor: zero play would make singular priors)
    est_cfg = dataclasses.replace(est_cfg, play_deg=max(scen.play.play_deg, 0.01), **(estimator_overrides or {}))
    with SimWorld(scen, rig, object_name, seed=seed, placement_index=placement_index) as world:
        model = world.object
        pipeline = Pipeline(rig, model, est_cfg, settings=settings or PipelineSettings(),
                            **({} if modes is None else {"modes": tuple(modes)}))
        writer = None
        if out is not None:
            metadata = {"object": object_metadata(model.config.name, getattr(model, "source_path", None)),
                        **world.metadata()}
            metadata["vtloc_session"] = {"estimator_config": json.dumps(dataclasses.asdict(est_cfg)),
                                         "pipeline_settings": json.dumps(dataclasses.asdict(pipeline.settings))}
            writer = LogWriter(out, rig=rig, metadata=metadata, color_encoding=color_encoding,
                               flush_interval_s=math.inf, background_flush=False)
        try:
            sink = RecordingSink(pipeline, writer, on_record=on_record)
            fed = FeedingWorld(world, sink)
            contact_obj = np.asarray(model.config.contact(contact_name).point_m if contact_name
                                     else model.config.contact_point_m, dtype=np.float64)
            target = (world.world_T_obj @ np.r_[contact_obj, 1.0])[:3]
            # The POE goal is only the fallback until vision is trusted: one registration per cm keeps it
            # a third of the cost (the benchmarks of the fused session were measured so).
            goal = FusedGoal(pipeline, contact_obj, POECorrector(rig, "improved", OracleTarget(target),
                                                                 improved_stride=3))
            bar = _progress(progress, scen.waypoints)
            servo_info: dict = {"enabled": servo}
            if servo:
                n = scen.waypoints
                if hook_replans is None:
                    hook_replans = final_replans(n)
                schedule = ServoSchedule(windows=((round(0.2 * n), round(0.4 * n)), (round(0.6 * n), round(0.8 * n))),
                                         final_waypoint=n, hook_replans=tuple(hook_replans))
                result = run_servo(fed, goal, schedule, goal_hook=goal)
                servo_info.update(final_xy_error_mm=1e3 * result.final_error_m, goal_choices=goal.choices,
                                  initial_goal=world.initial_goal.tolist(), target=target.tolist(),
                                  final_position=result.final_position.tolist(),
                                  final_fk_position=world.motion.current_fk[:3, 3].tolist())
            else:
                for k in range(1, scen.waypoints + 1):
                    fed.advance(k)
                    bar.update(1)
            bar.close()
            if touch:
                fed.touch()
            final = pipeline.finish()
            sink.on_step(pipeline.steps[-1]) if pipeline.steps else None
            if writer is not None and pipeline.steps:
                _write_final(writer, pipeline, final, model)
        finally:
            if writer is not None:
                writer.close()
        scores = score_estimates(final, pipeline.estimators, sink.truth, rig.gelsight.hand_T_gel.matrix(),
                                 model.config.symmetry, gel_distance_m=1e-3 * rig.gelsight.gel_distance_mm)
        paper = pipeline.paper_vision.result if pipeline.paper_vision is not None else None
        if scores and paper is not None and paper.world_T_obj is not None:
            # the sequential touch's prior, scored like a mode: the paper's vision alone (it reported ±1.5 cm)
            scores["paper_vision"] = pose_error(paper.world_T_obj, sink.truth.at(paper.stamp_ns)[0].world_T_obj,
                                                model.config.symmetry).as_dict()
        gt, _ = sink.truth.at(None)
        return FusedSessionResult(model.config.name, scen.name, int(seed), placement_index, final, scores,
                                  servo_info, pipeline.diagnostics(), sink.track,
                                  None if gt is None else gt.world_T_obj, time.perf_counter() - t0,
                                  None if out is None else str(out), pipeline)


def _write_final(writer, pipeline: Pipeline, final: dict, model) -> None:
    stamp = pipeline.steps[-1].stamp_ns
    fused = final.get("fused") or next(iter(final.values()))
    summary = {m: {"world_T_obj": e.world_T_obj.tolist(), "constrained": bool(e.constrained), "solver": e.solver}
               for m, e in final.items()}
    writer.write_estimate(stamp + 1, fused.world_T_obj, fused.cov, {"final": True, "modes": summary})
    writer.write_mesh(stamp + 1, model.visual_mesh.vertices, model.visual_mesh.faces, fused.world_T_obj)


def _progress(enabled: bool, total: int):
    from tqdm import tqdm

    return tqdm(total=total, desc="fused approach", unit="wp", disable=not enabled, leave=False)


# The demo's budget on a loaded 2-core machine: the paper scenario with the hand at 0.25 m/s (fewer
# frames to render), keyframes every 1 cm, and the paper's tactile aligner on its two coarsest levels.
DEMO_SCENARIO_OVERRIDES = {"hand_speed_mps": 0.25}
DEMO_ESTIMATOR_OVERRIDES = {"keyframe_travel_m": DEMO_KEYFRAME_TRAVEL_M}
DEMO_SETTINGS = PipelineSettings(paper_levels=(3, 4), paper_iterations=10)


def error_rows(result: FusedSessionResult) -> tuple[list[str], list[list[str]]]:
    """The demo's table: per mode, world and contact-frame errors (or why there is none)."""
    headers = ["mode", "constrained", "world trans mm", "world rot deg", "contact trans mm", "contact rot deg",
               "touch point mm"]
    rows = []
    modes = result.scores.get("modes", {})
    for mode, est in result.final.items():
        s = modes.get(mode)
        if s is None:
            rows.append([mode, str(est.constrained), "n/a", "n/a", "n/a", "n/a", "n/a"])
            continue
        c = s.get("contact") or {}
        rows.append([mode, str(est.constrained), f"{s['world']['trans_mm']:.2f}", f"{s['world']['rot_deg']:.2f}",
                     f"{c.get('trans_mm', float('nan')):.2f}", f"{c.get('rot_deg', float('nan')):.2f}",
                     f"{s.get('touch_point_mm', float('nan')):.2f}"])
    paper = result.scores.get("paper_vision")
    if paper:   # not a mode: the paper's edge pose alone, where the sequential touch starts from
        rows.append(["paper vision (sequential's prior)", "-", f"{paper['trans_mm']:.2f}", f"{paper['rot_deg']:.2f}",
                     "-", "-", "-"])
    floor = result.scores.get("play_floor")
    if floor:
        rows.append(["play floor", "-", f"{floor['trans_mm']:.2f}", f"{floor['rot_deg']:.2f}", "-", "-", "-"])
    return headers, rows


def run_demo(out_dir: str | Path, object_name: str = "box_cutter", scenario: str = "paper", seed: int = 0,
             progress: bool = True, servo: bool = True, on_record=None) -> tuple[FusedSessionResult, dict]:
    """The main job on the embedded default: fused servo, touch, scores; writes an MCAP and a PNG."""
    from vtloc.fusion.eval.plots import write_report_png

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    log_path, png_path = out_dir / "fused.mcap", out_dir / "report.png"
    result = run_fused_session(object_name, scenario, seed, out=log_path, scenario_overrides=DEMO_SCENARIO_OVERRIDES,
                               estimator_overrides=DEMO_ESTIMATOR_OVERRIDES, settings=DEMO_SETTINGS,
                               servo=servo, progress=progress, on_record=on_record)
    headers, rows = error_rows(result)
    model = result.pipeline.obj
    write_report_png(png_path, result.track, result.final, model.visual_mesh, result.truth_world_T_obj,
                     model.config.contact_point_m,
                     f"vtloc demo: {result.object}, scenario {result.scenario} (hand 0.25 m/s), seed {seed}",
                     [headers, *rows])
    summary = {"object": result.object, "scenario": result.scenario, "seed": seed, "log": str(log_path),
               "report_png": str(png_path), "wall_s": result.wall_s, "scores": result.scores,
               "servo": result.servo, "diagnostics": result.diagnostics,
               "final": {m: estimate_json(e) for m, e in result.final.items()}}
    return result, summary


def estimate_json(est) -> dict:
    """An estimate as JSON: pose, covariance, predicted contact point, whether it is constrained."""
    contact = est.predicted_contact_obj
    return {"world_T_obj": np.asarray(est.world_T_obj).tolist(), "cov": np.asarray(est.cov).tolist(),
            "constrained": bool(est.constrained), "solver": est.solver,
            "predicted_contact_obj": None if contact is None else np.asarray(contact).tolist()}
