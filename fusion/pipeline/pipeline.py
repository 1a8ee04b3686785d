"""Records in, measurements out, estimators updated: the one path every source takes.

``Pipeline.consume(record)`` takes records in time order from any source (sim, replay, robot) and runs
the frontends on them, each with the method ``settings.frontends`` chooses (``frontend_choice``): a POE
heading per camera every ``heading_every_m`` of camera travel (the paper's Algorithm 1 every
``paper_heading_every_m``, its covariance widened by the rotation it does not remove), an edge-based
camera pose every ``edge_every_m`` inside the usable range (the paper's, at the rate its cost allows:
``paper_edges``), and GelSight reconstruction plus alignment when a touch ends. Every measurement goes to
one estimator per mode, so one run compares ``vision``, ``sequential`` and ``fused`` on the same
frontends. The sequential mode's touch starts from the paper's edge pose on the last edge frames
(``paper_vision``) with the paper's edge frontend, as in the paper's pipeline, else from vision's
estimate (the touch: ``touch.TouchFrontend``, which the pipeline owns; the heading schedule:
``headings``). Ground truth is never looked at here.

Edge solves are screened before any estimator sees them (``screen``): a converged solve can still be
wrong, and the first one initializes the object pose. Records that arrive out of order for their stream
are dropped and counted; gaps and missing streams are reported by ``diagnostics()``.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass

import numpy as np

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.core.measurements import CamPose, Heading
from vtloc.frontends.core.poses import inverse
from vtloc.frontends.core.records import CameraFrame, GelSightFrame, RobotState
from vtloc.frontends.core.rig import RigConfig
from vtloc.frontends.edges.images import frame_edges
from vtloc.frontends.edges.improved import solve
from vtloc.frontends.edges.model import EdgeModel
from vtloc.fusion.estimator.config import EstimatorConfig
from vtloc.fusion.estimator.estimator import MODES, Estimate, Estimator
from vtloc.fusion.pipeline.headings import TABLE_NORMAL_WORLD, HeadingsAhead, HeadingSchedule, compute_heading
from vtloc.fusion.pipeline.look_alikes import LookAlikes
from vtloc.fusion.pipeline.paper_edges import PaperEdges
from vtloc.fusion.pipeline.paper_vision import EdgeFrame, PaperVision
from vtloc.fusion.pipeline.screen import EdgeScreen, despeckle_depth, turn_cam_pose
from vtloc.fusion.pipeline.settings import PipelineSettings
from vtloc.fusion.pipeline.streams import StreamCheck
from vtloc.fusion.pipeline.touch import TouchFrontend, TouchResult, decision_dict, wrong_touches
from vtloc.fusion.pipeline.turns import TouchTurn, TurnCheck, screened

log = logging.getLogger(__name__)

DEFAULT_SETTINGS = PipelineSettings()
FLIP_COST_RATIO = 0.9     # the turned solve must fit clearly better to replace the agreed pose


@dataclass
class Step:
    """The estimates after one update."""

    stamp_ns: int
    estimates: dict[str, Estimate]


class Pipeline:
    def __init__(self, rig: RigConfig, obj, est_config: EstimatorConfig, *, modes=MODES,
                 settings: PipelineSettings = DEFAULT_SETTINGS, calibration=None, batch: bool = False,
                 headings_ahead: HeadingsAhead | None = None):
        self.rig = rig
        self.obj = obj
        self.settings = settings
        self.batch = batch
        self._est_config, self._modes = est_config, tuple(modes)
        self.estimators = self._new_estimators()
        self._inputs: list[RobotState | Heading | CamPose] = []   # what the estimators got, in order (a re-seed)
        self.reseeded = False
        self.look_alikes = LookAlikes(settings, rig.safety.table_z_m)
        self.edge_model = EdgeModel(obj.edge_model_mesh) if settings.edges else None
        self.choice = settings.frontends
        paper_prior = settings.sequential_from_paper and "sequential" in self._modes
        self.paper_vision = PaperVision(self.edge_model) if paper_prior and self.edge_model is not None else None
        self.paper_edges = PaperEdges(self.edge_model, settings.paper_edge_every_m) \
            if self.choice.edges == "paper" and self.edge_model is not None else None
        self.screen = EdgeScreen(settings.edge_min_consistent, settings.edge_agree_m, settings.edge_agree_deg,
                                 settings.edge_gate_m, settings.edge_gate_deg)
        self.streams = StreamCheck(rig)
        self.turns = TurnCheck(obj.mesh, FLIP_COST_RATIO, settings.flip_votes)
        turn_check = settings.touch and self.choice.tactile != "paper"
        self.touch_turn = TouchTurn(obj.mesh, settings.touch_turn_ratio if turn_check else 0.0,
                                    getattr(obj, "symmetry", None))
        self.touch = TouchFrontend(rig, obj.mesh, settings, calibration)
        self._fk: np.ndarray | None = None
        self._headings = HeadingSchedule(settings.heading_spacing_m)
        self.headings_ahead = headings_ahead
        self._edge_at: dict[str, np.ndarray] = {}
        self._keyframes_since_update = 0
        self._dirty = False
        self.steps: list[Step] = []
        self.touches: list[TouchResult] = []
        self.headings: list = []
        self.cam_poses: list = []
        self.timings_ms: dict[str, list[float]] = {"poe": [], "poe_paper": [], "edge_images": [], "edges": [],
                                                   "edges_paper": [], "tactile": [], "align": [], "align_paper": [],
                                                   "paper_information": [], "paper_vision": [], "update": []}
        self.counts = {"frames": 0, "robot_states": 0, "gelsight_frames": 0, "ignored": 0,
                       "undecodable_frames": 0}
        self._undecodable: set[tuple[str, int]] = set()   # (camera, stamp): each frame counted once
        if settings.touch:
            self.touch.prepare()

    def _new_estimators(self) -> dict[str, Estimator]:
        # the modes see the same inputs: only the first warns of a skipped one
        return {m: Estimator(self.rig, self._est_config, mode=m, mesh=self.obj.mesh, warn_skips=i == 0)
                for i, m in enumerate(self._modes)}

    # ----------------------------------------------------------------------------------------- input
    @property
    def fused(self) -> Estimator:
        return self.estimators.get("fused") or next(iter(self.estimators.values()))

    def consume(self, record) -> Step | None:
        """Take one record; returns the new estimates when it triggered an update."""
        if not self.streams.accept(record):
            return None   # out of order for its stream: the estimator needs time order
        if isinstance(record, RobotState):
            return self._robot_state(record)
        if isinstance(record, CameraFrame):
            self.counts["frames"] += 1
            self._camera_frame(record)
        elif isinstance(record, GelSightFrame):
            self.counts["gelsight_frames"] += 1
            self._gelsight_frame(record)
        else:
            self.counts["ignored"] += 1  # ground truth and anything else the estimator must not see
        return None

    def finish(self) -> dict[str, Estimate]:
        """Process a touch still pending, run a final full update (or batch), return the estimates by mode."""
        pressed = self.touch.take_pending()
        if pressed is not None:
            self._process_touch(pressed)
        else:
            self._paper_last_frame()
        final = {}
        for m, est in self.estimators.items():
            final[m] = est.batch() if self.batch and m != "sequential" else est.update(relinearize_all=True)
        if self._fk is not None:
            self.steps.append(Step(self.steps[-1].stamp_ns if self.steps else 0, final))
        return final

    def diagnostics(self) -> dict:
        """What the run saw and what it missed (streams, gaps, order), and what the frontends produced."""
        return {
            "counts": dict(self.counts),
            "streams": self.streams.report(),
            "headings": {"total": len(self.headings), "valid": sum(bool(h.valid) for h in self.headings)},
            "cam_poses": {"solves": len(self.cam_poses), "converged": sum(bool(c.converged) for c in self.cam_poses),
                          **self.screen.report()},
            "reseeded_turned": self.reseeded, "vision_restarts": self.screen.restarts,
            "frontends": self.choice.name,
            "paper_vision": None if self.paper_vision is None or self.paper_vision.result is None
            else self.paper_vision.result.as_dict(),
            "paper_edges": None if self.paper_edges is None else self.paper_edges.solves,
            "flip_checks": self.turns.checks[-20:],
            "touch_turn": self.touch_turn.record,
            "touches": [{"stamp_ns": t.stamp_ns,
                         "valid": bool(t.fused is not None and t.fused.valid),
                         "reason": getattr(t.fused, "reason", ""),
                         "decisions": {m: decision_dict(d) for m, d in t.decisions.items()},
                         "probes": {name: decision_dict(d) for name, d in t.probes.items()}}
                        for t in self.touches],
            "timings_ms": {k: {"n": len(v), "median": float(np.median(v)) if v else None,
                               "total": float(np.sum(v))} for k, v in self.timings_ms.items()},
        }

    # ------------------------------------------------------------------------------------- handlers
    def _robot_state(self, state: RobotState) -> Step | None:
        self.counts["robot_states"] += 1
        self._fk = state.world_T_hand
        self._inputs.append(state)
        made = [est.add_robot_state(state) for est in self.estimators.values()]
        if not any(made):
            return None
        self._keyframes_since_update += 1
        if self._keyframes_since_update < self.settings.update_every_keyframes and not self._dirty:
            return None
        return self.update(state.stamp_ns)

    def update(self, stamp_ns: int) -> Step:
        """One update of every estimator; the step is kept for the report."""
        t0 = time.perf_counter()
        estimates = {m: est.update() for m, est in self.estimators.items()}
        self.timings_ms["update"].append(1e3 * (time.perf_counter() - t0))
        self._keyframes_since_update, self._dirty = 0, False
        step = Step(stamp_ns, estimates)
        self.steps.append(step)
        return step

    def object_estimate(self, mode: str = "fused") -> np.ndarray | None:
        """``world_T_obj`` of a mode after the latest update, or None while vision is not yet trusted."""
        if not self.screen.trusted:
            return None
        for step in reversed(self.steps):
            est = step.estimates.get(mode) or next(iter(step.estimates.values()))
            return est.world_T_obj if est.constrained else None
        return self.screen.reference

    def latest(self, mode: str = "fused") -> Estimate | None:
        for step in reversed(self.steps):
            if mode in step.estimates:
                return step.estimates[mode]
        return None

    def _world_T_cam(self, camera_id: str) -> np.ndarray | None:
        if self._fk is None:
            return None
        return self._fk @ self.rig.hand_T_cam_matrix(camera_id)

    def _camera_frame(self, frame: CameraFrame) -> None:
        try:
            cam = self.rig.camera(frame.camera_id)
        except KeyError:
            self.counts["ignored"] += 1
            return
        world_T_cam = self._world_T_cam(frame.camera_id)
        if world_T_cam is None:
            return  # no kinematics yet: nothing to anchor a measurement to
        if self.settings.poe:
            self._maybe_heading(frame, cam, world_T_cam)
        if self.settings.edges and self.paper_edges is not None:
            self._paper_edge_frame(frame, cam, world_T_cam)
        elif self.settings.edges:
            last = self._edge_at.get(frame.camera_id)
            if last is None or np.linalg.norm(world_T_cam[:3, 3] - last) >= self.settings.edge_every_m:
                # where the camera was at the exposure: FK at the latency-corrected stamp, the estimated
                # extrinsic (the rig's, until the estimator knows better)
                exposed = self.fused.world_T_cam(frame.camera_id, frame.stamp_ns)
                if self._edge_pose(frame, cam, world_T_cam if exposed is None else exposed):
                    self._edge_at[frame.camera_id] = world_T_cam[:3, 3].copy()

    def _maybe_heading(self, frame: CameraFrame, cam, world_T_cam: np.ndarray) -> None:
        """A heading between the anchor frame and this one once the camera moved far enough (decimated)."""
        pair = self._headings.offer(frame, world_T_cam)
        if pair is None:
            return
        prev, world_T_cam0 = pair
        t0 = time.perf_counter()
        heading = None
        if self.headings_ahead is not None:
            heading = self.headings_ahead.take(cam.name, prev.stamp_ns, frame.stamp_ns)
        if heading is None:
            heading = compute_heading(prev, frame, cam, world_T_cam0, self.choice.poe)
        if self.choice.poe == "paper":
            heading = self._paper_heading_noise(heading, cam, world_T_cam0, world_T_cam)
        # computing, or waiting for the worker
        self.timings_ms["poe_paper" if self.choice.poe == "paper" else "poe"].append(1e3 * (time.perf_counter() - t0))
        for f in (prev, frame):
            if f.undecodable:
                self._count_undecodable(f)
        self.headings.append(heading)
        self._inputs.append(heading)
        for est in self.estimators.values():
            est.add_heading(heading)

    def _paper_heading_noise(self, heading: Heading, cam, world_T_cam0: np.ndarray, world_T_cam1: np.ndarray):
        """The paper's POE with the noise of the inter-frame rotation it does not remove: the wrist play
        drawn afresh at each frame, √2 · play per axis between two (``poe.paper.with_rotation_noise``)."""
        from vtloc.frontends.poe.paper import with_rotation_noise

        axial = float((world_T_cam1[:3, 3] - world_T_cam0[:3, 3]) @ world_T_cam0[:3, 2])
        sigma = np.sqrt(2.0) * np.radians(self._est_config.play_deg)
        return with_rotation_noise(heading, 0.5 * (cam.K[0, 0] + cam.K[1, 1]), self._expected_range_m(world_T_cam0),
                                   axial, sigma, (cam.width, cam.height))

    def _count_undecodable(self, frame: CameraFrame) -> None:
        """Count a frame whose colour image failed to decode, once, whichever frontend read it first."""
        self._undecodable.add((frame.camera_id, int(frame.stamp_ns)))
        self.counts["undecodable_frames"] = len(self._undecodable)

    def _gelsight_frame(self, frame: GelSightFrame) -> None:
        if not self.settings.touch:
            return
        pressed = self.touch.offer(frame)
        if pressed is not None:
            self._process_touch(pressed)

    def _process_touch(self, frame: GelSightFrame) -> None:
        """Measure a touch from the freshest estimate and give it to every estimator."""
        self._paper_last_frame()
        if self.steps:
            self.update(self.steps[-1].stamp_ns)   # the touch aligns from the freshest visual estimate
        prior = self.object_estimate("fused")
        if prior is not None and self._fk is not None and not self.touches:
            prior = self._turn_by_touch(frame, prior)
        sequential = self._sequential_prior if "sequential" in self.estimators else None
        result, seq_prior_cov = self.touch.measure(frame, self._fk, prior, sequential, self.timings_ms)
        if self.settings.probe_wrong_touches and "fused" in self.estimators and result.fused is not None \
                and result.fused.valid:
            result.probes = {name: self.estimators["fused"].probe_tactile(wrong)
                             for name, wrong in wrong_touches(result.fused).items()}
        for mode, est in self.estimators.items():
            if mode == "sequential":
                result.decisions[mode] = est.add_tactile(result.sequential or result.fused, prior_cov=seq_prior_cov)
            else:
                result.decisions[mode] = est.add_tactile(result.fused)
        self.touches.append(result)
        self._dirty = True

    def _turn_by_touch(self, frame: GelSightFrame, prior: np.ndarray) -> np.ndarray:
        """The first touch settles the turns the outline cannot tell (``turns.TouchTurn``: a square board's
        quarter turns, which no edge cost separates); on a clearly better turn every estimator is re-seeded
        turned. Returns the prior the touch then aligns from."""
        turn = self.touch_turn.decide(lambda turns: self.touch.turn_costs(frame, self._fk, prior, turns,
                                                                           self.timings_ms))
        if turn is None:
            return prior
        self._replay(lambda pose: turn_cam_pose(pose, turn))
        self.update(self.steps[-1].stamp_ns if self.steps else 0)
        turned = self.object_estimate("fused")
        self.screen.reference = prior @ turn if turned is None else turned
        return self.screen.reference

    def _sequential_prior(self):
        """(``world_T_obj``, its covariance or None) the paper's aligner starts from: the paper's own last
        visual estimate (``paper_vision``), or vtloc's vision estimate (covariance None: the sequential
        estimator's own) when so configured or when the paper's edge pose failed (logged, and in
        ``diagnostics()["paper_vision"]``)."""
        if self.paper_vision is not None:
            t0 = time.perf_counter()
            paper = self.paper_vision.estimate()
            self.timings_ms["paper_vision"].append(1e3 * (time.perf_counter() - t0))
            if paper.world_T_obj is not None:
                return paper.world_T_obj, paper.cov
            log.warning("sequential: the paper's edge pose failed (%s); its touch aligns from vtloc's vision",
                        paper.reason)
        return (self.object_estimate("vision") if "vision" in self.estimators else self.object_estimate()), None

    def _expected_range_m(self, world_T_cam: np.ndarray) -> float:
        """Distance along the optical axis to the object: from the estimate, else to the table plane."""
        world_T_obj = self.object_estimate()
        if world_T_obj is not None:
            p = inverse(world_T_cam) @ world_T_obj @ np.r_[self.obj.mesh.centroid, 1.0]
            return float(p[2])
        axis = world_T_cam[:3, 2]
        if axis[2] >= -1e-3:
            return float("inf")
        return float(-world_T_cam[2, 3] / axis[2])

    def _edge_pose(self, frame: CameraFrame, cam, world_T_cam: np.ndarray) -> bool:
        range_m = self._expected_range_m(world_T_cam)
        if not cam.color_min_range_m <= range_m <= self.settings.edge_max_range_m:
            return False
        world_T_obj = self.object_estimate()
        prior = None if world_T_obj is None else inverse(world_T_cam) @ world_T_obj
        up_cam = world_T_cam[:3, :3].T @ TABLE_NORMAL_WORLD
        t0 = time.perf_counter()
        try:
            rgb = frame.rgb                       # a replayed frame is decoded here, on first use
        except InputError as exc:
            self._count_undecodable(frame)
            log.warning("edge pose skipped: %s", exc)
            return False
        depth = despeckle_depth(frame.depth_m, self.settings.depth_median_px)
        self.look_alikes.remember_depth(frame.stamp_ns, world_T_cam, cam.K, depth)
        edges = frame_edges(rgb, depth, range_m, cam)
        self.timings_ms["edge_images"].append(1e3 * (time.perf_counter() - t0))
        if not edges.valid:
            return False
        solve_from = self._solve_from(edges, cam, depth, up_cam, range_m, frame, world_T_cam)
        pose = solve_from(prior)
        self.cam_poses.append(pose)
        if self.look_alikes.failed_again(pose, prior):
            self._reacquire()
            return False
        if self.paper_vision is not None and pose.converged:
            self.paper_vision.offer(EdgeFrame(int(frame.stamp_ns), cam.name, edges, cam.K, depth, up_cam,
                                              float(range_m), world_T_cam.copy()))
        was_trusted = self.screen.trusted
        latest = self.latest("fused") if world_T_obj is not None else None
        admitted = self.screen.screen(pose, world_T_cam, range_m, world_T_obj, None if latest is None else latest.cov)
        if admitted:   # the turned retries are held to the same plausibility (``turns.screened``)
            solve_turned = screened(solve_from, world_T_cam, range_m, self.settings.edge_gate_m,
                                    self.settings.edge_gate_deg, self.screen.drop)
        if admitted and not was_trusted:
            admitted = self._resolve_flip(admitted, solve_turned, world_T_cam)
        elif admitted and not self.reseeded and not self.touches and range_m <= self.settings.flip_check_range_m:
            if self._turn_vote(admitted[-1], solve_turned, frame, cam, range_m):
                return pose.converged
        self._admit(admitted)
        return pose.converged

    def _paper_edge_frame(self, frame: CameraFrame, cam, world_T_cam: np.ndarray) -> None:
        """The paper's edge frontend: its camera's frames inside the range, solved when due (``paper_edges``)."""
        range_m = self._expected_range_m(world_T_cam)
        if frame.camera_id != self.paper_edges.camera or \
                not cam.color_min_range_m <= range_m <= self.settings.edge_max_range_m:
            return
        exposed = self.fused.world_T_cam(frame.camera_id, frame.stamp_ns)
        due = self.paper_edges.offer(frame, world_T_cam if exposed is None else exposed, range_m)
        if due is not None:
            self._paper_edge_solve(due, cam)

    def _paper_last_frame(self) -> None:
        """Before the touch (or at the end): the paper's solve on its camera's last frame, if not yet run."""
        pending = self.paper_edges.take_last() if self.paper_edges is not None else None
        if pending is not None:
            self._paper_edge_solve(pending, self.rig.camera(pending.frame.camera_id))

    def _paper_edge_solve(self, pending, cam) -> None:
        frame, world_T_cam, range_m = pending.frame, pending.world_T_cam, pending.range_m
        t0 = time.perf_counter()
        try:
            rgb = frame.rgb
        except InputError as exc:
            self._count_undecodable(frame)
            log.warning("edge pose (paper) skipped: %s", exc)
            return
        depth = despeckle_depth(frame.depth_m, self.settings.depth_median_px)
        edges = frame_edges(rgb, depth, range_m, cam)
        self.timings_ms["edge_images"].append(1e3 * (time.perf_counter() - t0))
        if not edges.valid:
            return
        up_cam = world_T_cam[:3, :3].T @ TABLE_NORMAL_WORLD
        result = self.paper_edges.solve(edges, cam, depth, up_cam, pending)
        self.timings_ms["edges_paper"].append(result.solve_ms)
        pose = result.pose
        self.cam_poses.append(pose)
        if self.paper_vision is not None:
            self.paper_vision.offer(EdgeFrame(int(frame.stamp_ns), cam.name, edges, cam.K, depth, up_cam,
                                              float(range_m), world_T_cam.copy()), solved=pose)
        world_T_obj = self.object_estimate()
        latest = self.latest("fused") if world_T_obj is not None else None
        admitted = self.screen.screen(pose, world_T_cam, range_m, world_T_obj, None if latest is None else latest.cov)
        self._admit(admitted)

    def _admit(self, admitted: list[CamPose]) -> None:
        """Screened camera poses to every estimator, their covariance inflated (``edge_cov_inflation``)."""
        admitted = [dataclasses.replace(p, cov=self.settings.edge_cov_inflation * p.cov) for p in admitted]
        for p in admitted:
            self._inputs.append(p)
            for e in self.estimators.values():
                e.add_cam_pose(p)
        if admitted:
            self._dirty = True

    def _solve_from(self, edges, cam, depth, up_cam, range_m, frame, world_T_cam):
        """The edge solve on this frame's edges, as a function of the prior ``cam_T_obj`` (None: the coarse
        step): the frame's own solve and its turned retries share it. Each fit must agree with the measured
        depth (``edge_depth_check``) and leave the object on the table (``edge_rests_on_table``)."""
        table, depth_check = self.look_alikes.checks(cam.K, depth, frame.stamp_ns, world_T_cam, range_m)

        def solve_from(prior):
            result = solve(edges, cam.K, self.edge_model, prior=prior, depth_m=depth, up_cam=up_cam,
                           default_depth_m=range_m, up_sigma_rad=np.radians(self.settings.edge_up_sigma_deg),
                           stamp_ns=frame.stamp_ns, camera_id=cam.name, table=table,
                           depth_check=depth_check)
            self.timings_ms["edges"].append(result.solve_ms)
            return result.pose
        return solve_from

    def _resolve_flip(self, admitted, solve_from, world_T_cam):
        """At first trust, also solve from the agreed pose turned by π (``edge_turns``); if that fits the
        same image clearly better, it replaces the agreed pose."""
        latest = admitted[-1]
        turned, record = self.turns.best_turned(latest, solve_from)
        self.screen.flip_check = record
        if turned is None:
            return admitted
        log.info("edge pose turned by pi at first trust: cost %.3f < %.3f", turned.cost, latest.cost)
        self.screen.reference = world_T_cam @ turned.cam_T_obj
        return [turned]

    def _turn_vote(self, pose, solve_from, frame, cam, range_m) -> bool:
        """Closer in, the outline's details show: if the turned pose keeps fitting better, the estimate
        started on the wrong half turn. Re-seed every estimator (turning every camera pose they got) and return
        True; the current solve is then already in, turned."""
        turned = self.turns.vote(pose, solve_from, stamp_ns=int(frame.stamp_ns), camera=cam.name,
                                 range_m=float(range_m))
        if turned is None:
            return False
        self._reseed(turned)
        return True

    def _reseed(self, current) -> None:
        self.reseeded = True
        self._replay(lambda pose: turn_cam_pose(pose, self.turns.flip))
        current = dataclasses.replace(current, cov=self.settings.edge_cov_inflation * current.cov)
        self._inputs.append(current)
        for e in self.estimators.values():
            e.add_cam_pose(current)
        self.screen.reference = None
        self.update(self.steps[-1].stamp_ns if self.steps else 0)

    def _reacquire(self) -> None:
        """Vision was trusted on a look-alike (fits from the estimate keep leaving the object off the table or
        against the depth): forget every camera pose and start over from the coarse step; solves where the
        estimate was are dropped from now on."""
        log.warning("edge fits from the estimate keep leaving the object off the table or against the depth: "
                    "vision starts over")
        refuted = self.object_estimate()
        self._replay(lambda pose: None)
        self.screen.restart(refuted)
        self.update(self.steps[-1].stamp_ns if self.steps else 0)   # no step may hold the look-alike now

    def _replay(self, cam_pose) -> None:
        """New estimators, given every input again; camera poses through ``cam_pose`` (None: left out)."""
        self.estimators = self._new_estimators()
        inputs, self._inputs = self._inputs, []
        for item in inputs:
            if isinstance(item, CamPose):
                item = cam_pose(item)
                if item is None:
                    continue
            self._inputs.append(item)
            for e in self.estimators.values():
                if isinstance(item, RobotState):
                    e.add_robot_state(item)
                elif isinstance(item, Heading):
                    e.add_heading(item)
                else:
                    e.add_cam_pose(item)
