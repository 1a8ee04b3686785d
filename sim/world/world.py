"""The record-producing synthetic world: an object on a table, a hand that approaches it with
wrist play, two hand cameras and a GelSight.

``SimWorld`` turns the motion's clock ticks into the records every source produces:
``RobotState`` (forward kinematics only), ``CameraFrame``, ``GelSightFrame`` and, because this is a sim,
``GroundTruth`` (the true hand pose, with play) and ``GelSightTruth``. The servo loop drives it with
``advance(to_waypoint)``, ``replan(goal, from_waypoint)`` and ``touch()``; ``records()`` is the whole
open-loop run as a stream.

In a real cell (the scenario's ``cell`` errors, see ``cell.py``) the world renders from the truth (the
true mounts, intrinsics, part and hand pose) but records what a real cell records: ``self.rig`` and
``self.object`` stay the nominal ones, and frames carry their arrival stamps, so records come out in
arrival order.

Everything that can be wrong with a scenario, a rig or an object is checked in the constructor, before
any scene is built or frame rendered.
"""

from __future__ import annotations

import dataclasses
import heapq
import json
import logging
from collections.abc import Iterator

import numpy as np
import trimesh

from vtloc.frontends.core.errors import ConfigError
from vtloc.frontends.core.poses import inverse, make_pose
from vtloc.frontends.core.records import CameraFrame, GelSightTruth, GroundTruth, Record, RobotState
from vtloc.frontends.core.rig import RigConfig
from vtloc.frontends.core.typed_config import to_dict
from vtloc.sim.world.calibration import CALIBRATION_BLOCK
from vtloc.sim.world.cameras import CameraSynth
from vtloc.sim.world.cell import displaced_part, draw_cell_errors, recorded_rig
from vtloc.sim.world.motion import ApproachMotion, Tick
from vtloc.sim.world.scenario import ScenarioConfig, draw_goal_error
from vtloc.sim.world.scene import table_texture

log = logging.getLogger(__name__)

TABLE_SLAB_M = 0.02        # thickness of the table slab the GelSight can press into


def resolve_object(obj):
    """An object model from a name or path (via the object library), or the given model as it is."""
    if obj == CALIBRATION_BLOCK:
        from vtloc.sim.world.calibration import calibration_block_model

        return calibration_block_model()
    if isinstance(obj, str):
        from vtloc.frontends.objects.library import load_object

        return load_object(obj)
    for attr in ("config", "mesh", "visual_mesh"):
        if not hasattr(obj, attr):
            raise ConfigError(f"object model {obj!r} lacks .{attr}")
    return obj


def placement_pose(mesh: trimesh.Trimesh, x_m: float, y_m: float, yaw_deg: float, table_z_m: float):
    """``world_T_obj`` resting on the table: yaw about world z, lowest vertex on the table top."""
    c, s = np.cos(np.deg2rad(yaw_deg)), np.sin(np.deg2rad(yaw_deg))
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    z = table_z_m - float(np.asarray(mesh.vertices)[:, 2].min())
    return make_pose(R, (x_m, y_m, z))


def clutter_meshes(cfg, world_T_obj: np.ndarray, obj_mesh, table_z_m: float, seed: int) -> list:
    """Other objects on the table (boxes and cylinders, 2–6 cm), seeded, beside the target but clear of it."""
    if cfg.objects == 0:
        return []
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xC177]))
    reach = float(np.linalg.norm(obj_mesh.extents[:2])) / 2
    out, placed = [], []
    for _ in range(cfg.objects):
        size = rng.uniform(0.02, 0.06, 3)
        mesh = (trimesh.creation.box(size) if rng.random() < 0.5
                else trimesh.creation.cylinder(radius=size[0] / 2, height=size[2], sections=24))
        mesh.apply_translation((0.0, 0.0, -float(mesh.bounds[0][2])))
        radius = float(np.linalg.norm(mesh.extents[:2])) / 2
        for _ in range(50):   # a spot clear of the target and of the others
            d = rng.uniform(cfg.min_distance_m, cfg.max_distance_m) + reach + radius
            angle = rng.uniform(0, 2 * np.pi)
            xy = world_T_obj[:2, 3] + d * np.array([np.cos(angle), np.sin(angle)])
            if all(np.linalg.norm(xy - p) > r + radius + 0.01 for p, r in placed):
                break
        placed.append((xy, radius))
        out.append((mesh, make_pose(_yaw(rng.uniform(0, 2 * np.pi)), (xy[0], xy[1], table_z_m))))
    return out


def _yaw(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class SimWorld:
    """One seeded synthetic approach. Call ``close()`` (or use ``with``) to free the renderers."""

    def __init__(self, scenario: ScenarioConfig, rig: RigConfig, obj, seed: int = 0,
                 placement_index: int = 0, render_cameras: bool = True, gelsight=None):
        """``rig``: the nominal rig. ``self.rig`` is what a run records: the nominal numbers with the
        calibration uncertainty the scenario claims (``scenario.rig_uncertainty``)."""
        self.scenario = scenario
        self.rig = recorded_rig(rig, scenario.rig_uncertainty)
        self.seed = int(seed)
        self.object = resolve_object(obj)
        placements = scenario.all_placements
        if not 0 <= placement_index < len(placements):
            raise ConfigError(f"placement_index {placement_index}: scenario {scenario.name} has "
                              f"{len(placements)} placements")
        self.placement_index = placement_index
        p = placements[placement_index]
        table = scenario.table
        self.world_T_obj = placement_pose(self.object.mesh, p.x_m, p.y_m, p.yaw_deg, table.z_m)
        contact = np.asarray(self.object.config.contact_point_m, dtype=np.float64)
        self.contact_world = (self.world_T_obj @ np.append(contact, 1.0))[:3]
        # Independent streams, so that changing the goal error leaves the play sequence as it was.
        goal_rng, play_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(self.seed).spawn(2))
        self.goal_error_xy = draw_goal_error(scenario.goal_error, goal_rng)
        self.initial_goal = self.contact_world + np.append(self.goal_error_xy, 0.0)
        self._check_on_table()
        self.motion = ApproachMotion(scenario, rig, self.initial_goal, play_rng)
        # the real cell's errors: what is rendered (the truth) differs from what is recorded (nominal)
        self.cell = draw_cell_errors(scenario.cell, self.rig, self.seed)
        self.true_rig = self.cell.true_rig
        self.part_visual_mesh = displaced_part(self.object.visual_mesh, scenario.cell.part, self.seed)
        self.part_mesh = displaced_part(self.object.mesh, scenario.cell.part, self.seed)
        self.clutter = clutter_meshes(scenario.cell.clutter, self.world_T_obj, self.object.mesh, table.z_m, self.seed)
        self.hand_T_cam = {c.name: c.hand_T_cam.matrix() for c in self.true_rig.cameras}
        self.hand_T_gel = self.true_rig.hand_T_gel_matrix()
        self.calibration = scenario.calibration
        self.planes: list = []
        if self.calibration is not None:
            self._calibration_session(rig, play_rng)
        self.in_contact = False
        self.contact_fk_z: float | None = None
        self._cameras: dict[str, CameraSynth] = {}
        cell_on = bool(scenario.cell.active())
        if render_cameras:
            texture = table_texture(table.texture_seed, table.texture_px)
            for i, cam in enumerate(self.true_rig.cameras):
                self._cameras[cam.name] = CameraSynth(cam, i, scenario.camera_noise, self.seed,
                                                      self.part_visual_mesh, self.world_T_obj, table, texture,
                                                      clutter=self.clutter, cell_errors=self.cell if cell_on else None,
                                                      planes=self.planes)
        self._gelsight = gelsight
        self._touch_mesh = None
        # frames stamped on arrival wait here until the sim clock passes their stamp: (stamp, order, record)
        self._arrivals: list[tuple[int, int, Record]] = []
        self._arrival_count = 0
        self._last_arrival: dict[str, int] = {}   # a host receives each stream's frames in order
        self._exposures: dict[tuple[str, int], int] = {}   # (stream, arrival stamp) -> exposure stamp

    def _calibration_session(self, rig: RigConfig, rng: np.random.Generator) -> None:
        """The board (rendered as a printed sheet) and the calibration motion instead of the approach: views
        planned with the nominal rig, as a user would, then touches of the block."""
        from vtloc.frontends.core.calibration_poses import plan_board_views
        from vtloc.sim.world.calibration_motion import CalibrationMotion, touch_poses
        from vtloc.sim.world.scene import TexturedPlane

        cal = self.calibration
        spec = cal.spec()
        self.world_T_board = cal.world_T_board(self.scenario.table.z_m)
        self.planes = [TexturedPlane(cal.texture(), self.world_T_board, spec.size_m)]
        views = plan_board_views(self.world_T_board, spec.size_m, spec.corners_m(), rig, cal.views.plan(),
                                 seed=self.seed) if cal.views.count else []
        gel = rig.gelsight
        touches = touch_poses(cal.touches, self.world_T_obj, rig.hand_T_gel_matrix(), gel.gel_distance_m, self.seed,
                              gel.width / gel.height)
        if not views and not touches:
            raise ConfigError(f"scenario {self.scenario.name}: a calibration session needs views or touches")
        self.motion = CalibrationMotion(self.scenario, rig, views, touches, rng, self._gap_along_tool)
        self.motion.in_flight_s = (max(self.cell.latency_ns.values()) + 4 * self.cell.jitter_ns) / 1e9

    def _gap_along_tool(self, world_T_hand_true: np.ndarray) -> float | None:
        """How far the gel is from the nearest surface along its axis (m), for a true hand pose."""
        from vtloc.frontends.gelsight.view import render_gel_geometry

        gel = self.true_rig.gelsight
        geom = render_gel_geometry(self.touch_mesh(), self.gel_T_obj(self.cell.true_hand(world_T_hand_true)), gel)
        if not geom.hit.any():
            return None
        return (float(np.nanmin(geom.z_mm)) - gel.gel_distance_mm) / 1000.0

    def _check_on_table(self) -> None:
        table = self.scenario.table
        name = self.scenario.name
        for what, xyz in (("the object's contact point", self.contact_world), ("the planned goal", self.initial_goal)):
            if not table.contains(xyz[0], xyz[1]):
                raise ConfigError(
                    f"scenario {name}: {what} ({xyz[0]:.3f}, {xyz[1]:.3f}) m lies off the table "
                    f"(centre {list(table.center_m)}, size {list(table.size_m)})"
                )
        corners = trimesh.transform_points(trimesh.bounds.corners(self.object.mesh.bounds), self.world_T_obj)
        for x, y, _ in corners:
            if not table.contains(x, y):
                raise ConfigError(f"scenario {name}: the object's footprint reaches ({x:.3f}, {y:.3f}) m, "
                                  f"off the table (centre {list(table.center_m)}, size {list(table.size_m)})")

    # --- poses ----------------------------------------------------------------------------------------
    def camera_pose(self, camera: str, world_T_hand: np.ndarray) -> np.ndarray:
        """``world_T_cam`` of a rig camera for a hand pose (true or FK)."""
        return np.asarray(world_T_hand) @ self.hand_T_cam[camera]

    @property
    def waypoint(self) -> int:
        return self.motion.waypoint

    @property
    def goal(self) -> np.ndarray:
        """The goal the current plan aims at (world, m)."""
        return self.motion.goal.copy()

    @property
    def stamp_ns(self) -> int:
        return self.motion.stamp_ns

    # --- driving --------------------------------------------------------------------------------------
    def advance(self, to_waypoint: int) -> list[Record]:
        """Move along the plan to ``to_waypoint`` and return the records on the way, in stamp order."""
        return self._records(self.motion.advance(to_waypoint))

    def replan(self, goal_world_xyz, from_waypoint: int | None = None) -> None:
        """Aim the waypoints after ``from_waypoint`` (default: the current one) at a new goal."""
        self.motion.replan(goal_world_xyz, from_waypoint)

    def touch(self) -> list[Record]:
        """Descend until the gel meets a surface, press ``touch.press_depth_mm`` in, and hold.

        The wrist play is frozen for the touch (the wrist is loaded). The descent is straight down in
        world, computed from the true gel pose so the press depth is the true one.
        """
        cfg = self.scenario.touch
        if self.contact_fk_z is not None:
            raise ConfigError("touch: this world has already touched; build a new SimWorld for another run")
        self.motion.play.frozen = True
        gap_m, cos_tilt = self._gap_to_surface()
        return self._touch(cfg, gap_m, cos_tilt)

    def _touch(self, cfg, gap_m, cos_tilt) -> list[Record]:
        if gap_m is None:
            log.warning("touch: nothing under the gel within %.3f m; descending without contact", cfg.max_travel_m)
            end = self.motion.position - np.array([0.0, 0.0, cfg.max_travel_m])
            return self._records(self.motion.move_to(end, cfg.speed_mps, gelsight=True), flush=True)
        down = np.array([0.0, 0.0, 1.0]) / cos_tilt
        self.contact_fk_z = float(self.motion.position[2] - gap_m / cos_tilt)
        ticks = []
        fast_m = gap_m - cfg.standoff_mm / 1000.0
        if fast_m > 0:   # a goal off the contact point can leave a long way down: cover it at hand speed
            ticks += self.motion.move_to(self.motion.position - fast_m * down, self.scenario.hand_speed_mps,
                                         gelsight=True)
            gap_m -= fast_m
        ticks += self.motion.move_to(self.motion.position - gap_m * down, cfg.speed_mps, gelsight=True)
        ticks += self.motion.move_to(self.motion.position - cfg.press_depth_mm / 1000.0 * down, cfg.speed_mps,
                                     gelsight=True)
        ticks += self.motion.hold(cfg.hold_s, gelsight=True)
        # In a real cell frames arrive late, so the touch's deepest frame arrives after the hold: the arm
        # lifts off (as the online session does) and keeps streaming its state while they arrive.
        in_flight_s = (max(self.cell.latency_ns.values()) + 4 * self.cell.jitter_ns) / 1e9
        if in_flight_s > 0:
            lift = cfg.press_depth_mm / 1000.0 + cfg.standoff_mm / 1000.0
            ticks += self.motion.move_to(self.motion.position + lift * down, cfg.speed_mps, gelsight=True)
            ticks += self.motion.hold(in_flight_s + 0.05, gelsight=True)
        return self._records(ticks, flush=True)

    def records(self) -> Iterator[Record]:
        """The whole open-loop run: the approach, waypoint by waypoint, then the touch (or the calibration
        session, one move or hold at a time)."""
        if self.calibration is not None:
            for chunk in self.calibration_chunks():
                yield from chunk
            return
        for k in range(self.motion.waypoint + 1, self.scenario.waypoints + 1):
            yield from self.advance(k)
        yield from self.touch()

    def calibration_chunks(self) -> Iterator[list[Record]]:
        """The calibration session's records, one move or hold at a time (the last one flushes)."""
        it = self.motion.segments()
        seg = next(it, None)
        while seg is not None:
            nxt = next(it, None)
            yield self._records(seg, flush=nxt is None)
            seg = nxt

    # --- touch geometry ------------------------------------------------------------------------------
    def touch_mesh(self) -> trimesh.Trimesh:
        """The object's full-relief mesh plus the table slab under it, in the object frame."""
        if self._touch_mesh is None:
            t = self.scenario.table
            slab = trimesh.creation.box((t.size_m[0], t.size_m[1], TABLE_SLAB_M))
            slab.apply_translation((t.center_m[0], t.center_m[1], t.z_m - TABLE_SLAB_M / 2))
            slab.apply_transform(inverse(self.world_T_obj))
            self._touch_mesh = trimesh.util.concatenate([self.part_mesh, slab])
        return self._touch_mesh

    def gel_T_obj(self, world_T_hand_true: np.ndarray) -> np.ndarray:
        return inverse(np.asarray(world_T_hand_true) @ self.hand_T_gel) @ self.world_T_obj

    def _gap_to_surface(self) -> tuple[float | None, float]:
        """Distance the gel plane must travel along its axis to first meet a surface, and the tilt cosine."""
        from vtloc.frontends.gelsight.view import render_gel_geometry

        true = self.cell.true_hand(self.motion.current_true)
        gel = self.true_rig.gelsight
        geom = render_gel_geometry(self.touch_mesh(), self.gel_T_obj(true), gel)
        if not geom.hit.any():
            return None, 1.0
        gap_m = (float(np.nanmin(geom.z_mm)) - gel.gel_distance_mm) / 1000.0
        gel_z_world = (true @ self.hand_T_gel)[:3, 2]
        cos_tilt = float(-gel_z_world[2])          # the gel looks down: its z axis is close to world -z
        return gap_m, cos_tilt

    def _gelsight_sim(self):
        if self._gelsight is None:
            from vtloc.sim.world.gelsight import GelSightSimulator

            self._gelsight = GelSightSimulator(self.true_rig.gelsight, seed=self.seed,
                                               noise_std=self.scenario.touch.gelsight_noise_dn / 255.0,
                                               brightness=self.cell.brightness)
        return self._gelsight

    # --- records -------------------------------------------------------------------------------------
    def _records(self, ticks: list[Tick], flush: bool = False) -> list[Record]:
        """The ticks' records in the order a host receives them: robot states and truth at their stamp,
        frames at their arrival stamp (the same in the perfect lab). ``flush``: the run ends here, so the
        frames still in flight arrive too."""
        out: list[Record] = []
        for tick in ticks:
            self._release(tick.stamp_ns, out)
            in_contact = self.contact_fk_z is not None and tick.world_T_hand_fk[2, 3] < self.contact_fk_z - 1e-9
            true_hand = self.cell.true_hand(tick.world_T_hand_true)
            gel_records = []
            if tick.gelsight:
                if self.calibration is not None:   # touches anywhere, at any tilt: the rendered contact decides
                    gel_records = self._gelsight_records(tick, true_hand, True)
                    in_contact = any(isinstance(r, GelSightTruth) and r.mask.any() for r in gel_records)
                else:
                    gel_records = self._gelsight_records(tick, true_hand, in_contact)
            if tick.robot:
                out.append(RobotState(tick.stamp_ns, tick.world_T_hand_fk))
            if tick.cameras or tick.gelsight:
                out.append(GroundTruth(tick.stamp_ns, self.world_T_obj, true_hand, in_contact))
            for name in tick.cameras:
                if name in self._cameras:
                    self._arrive(self._camera_frame(name, tick, true_hand), tick.stamp_ns, out)
            for rec in gel_records:
                self._arrive(rec, tick.stamp_ns, out)
        if flush:
            self._release(None, out)
        return out

    def _arrive(self, record: Record, now_ns: int, out: list[Record]) -> None:
        if record.stamp_ns <= now_ns:
            out.append(record)
        else:
            heapq.heappush(self._arrivals, (record.stamp_ns, self._arrival_count, record))
            self._arrival_count += 1

    def _release(self, now_ns: int | None, out: list[Record]) -> None:
        while self._arrivals and (now_ns is None or self._arrivals[0][0] <= now_ns):
            out.append(heapq.heappop(self._arrivals)[2])

    def _arrival_ns(self, stream: str, exposure_ns: int) -> int:
        """The arrival stamp of a frame exposed at ``exposure_ns``: late and jittered in a real cell, but
        after the stream's previous frame (a stream's frames arrive in order)."""
        rng = np.random.default_rng([self.seed, 0x57A3, sum(map(ord, stream)), int(exposure_ns)])
        arrival = self.cell.stamp_ns(stream, exposure_ns, rng)
        last = self._last_arrival.get(stream)
        if last is not None and arrival <= last:
            arrival = last + 1_000_000
        self._last_arrival[stream] = arrival
        if arrival != exposure_ns:
            self._exposures[(stream, arrival)] = exposure_ns
        return arrival

    def exposure_of(self, stream: str, stamp_ns: int) -> int:
        """When the frame of ``stream`` stamped ``stamp_ns`` was exposed (the sim knows; a real host does not)."""
        return self._exposures.get((stream, int(stamp_ns)), int(stamp_ns))

    def _camera_frame(self, name: str, tick: Tick, true_hand: np.ndarray) -> CameraFrame:
        arrival = self._arrival_ns(name, tick.stamp_ns)
        return self._cameras[name].render(self.camera_pose(name, true_hand), tick.stamp_ns, world_T_hand=true_hand,
                                          out_stamp_ns=arrival)

    def _gelsight_records(self, tick: Tick, true_hand: np.ndarray, in_contact: bool) -> list[Record]:
        sim = self._gelsight_sim()
        arrival = self._arrival_ns("gelsight", tick.stamp_ns)
        if not in_contact:
            return [dataclasses.replace(sim.background(tick.stamp_ns), stamp_ns=arrival)]
        frame, truth = sim.render(self.touch_mesh(), self.gel_T_obj(true_hand), tick.stamp_ns)
        return [dataclasses.replace(frame, stamp_ns=arrival), truth]

    # --- metadata and lifetime -----------------------------------------------------------------------
    def metadata(self) -> dict[str, dict[str, str]]:
        """What a log of this run needs to be reproduced (no wall-clock values: the log stays deterministic)."""
        cfg = self.object.config
        return {
            "sim": {
                "scenario": self.scenario.name,
                "scenario_config": json.dumps(to_dict(self.scenario), sort_keys=True),
                "seed": str(self.seed),
                "placement_index": str(self.placement_index),
                "object": cfg.name,
                "object_config": json.dumps(to_dict(cfg), sort_keys=True),
                "world_T_obj": json.dumps(self.world_T_obj.tolist()),
                "goal_error_xy_m": json.dumps(self.goal_error_xy.tolist()),
                "initial_goal_world_m": json.dumps(self.initial_goal.tolist()),
                "contact_point_world_m": json.dumps(self.contact_world.tolist()),
                **({"cell_truth": json.dumps(self.cell.truth(self.rig))} if self.scenario.cell.active() else {}),
                **(self._calibration_metadata() if self.calibration is not None else {}),
            }
        }

    def _calibration_metadata(self) -> dict[str, str]:
        """The board and the block where they truly are (the calibration commands' defaults and their truth)."""
        return {"calibration_board": str(self.calibration.spec()),
                "world_T_board": json.dumps(self.world_T_board.tolist()),
                "board_T_obj": json.dumps((inverse(self.world_T_board) @ self.world_T_obj).tolist())}

    def close(self) -> None:
        for cam in self._cameras.values():
            cam.close()
        self._cameras.clear()

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

