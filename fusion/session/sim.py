"""The sim session's log half: run a synthetic approach and record it to MCAP.

``record_sim_run`` builds a ``SimWorld`` for an object, a scenario and a seed, streams its open-loop run
(the approach, waypoint by waypoint, then the touch) into a ``LogWriter``, and reports what it wrote.
The log is deterministic for a seed: its stamps are sim time from a fixed epoch, and the writer closes
chunks by size and record count only, never by wall-clock interval. Only the writer's ``created_utc``
metadata differs between two runs.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from vtloc.frontends.core.errors import ConfigError
from vtloc.frontends.core.records import Record

log = logging.getLogger(__name__)


@dataclass
class SimRunSummary:
    path: str
    object: str
    scenario: str
    seed: int
    placement_index: int
    counts: dict[str, int] = field(default_factory=dict)
    duration_s: float = 0.0           # sim time covered by the log
    wall_s: float = 0.0               # wall time the run took
    goal_error_xy_m: list[float] = field(default_factory=list)
    initial_goal_world_m: list[float] = field(default_factory=list)
    contact_point_world_m: list[float] = field(default_factory=list)
    oracle_replan_at: int | None = None
    object_mesh: str | None = None     # a calibration session: the touched object's mesh, beside the log


def record_sim_run(out: str | Path, object_name: str | None = None, scenario: str = "paper", seed: int = 0,
                   rig: str = "ur5e_collocated", placement_index: int = 0, color_encoding: str = "jpeg",
                   progress: bool = False, on_record: Callable[[Record], None] | None = None,
                   scenario_overrides: dict | None = None, oracle_replan_at: int | None = None) -> SimRunSummary:
    """Simulate one open-loop approach (or the scenario's calibration session) and write it to ``out``;
    ``on_record`` sees every record too. ``object_name`` None: the scenario's object. A calibration session
    also writes the touched object's mesh beside the log (``<out>.object.stl``).

    ``oracle_replan_at = k`` replans at waypoint k toward the true contact point, from ground truth: a
    stand-in for a perfect servo (the demo uses it so that the touch lands on the object). Everything
    (object, scenario, rig) is loaded and checked before the log file is created.
    """
    from vtloc.frontends.core.rig import load_rig
    from vtloc.fusion.log.writer import LogWriter, object_metadata
    from vtloc.sim.world.scenario import load_scenario
    from vtloc.sim.world.world import SimWorld

    t0 = time.perf_counter()
    scen = load_scenario(scenario)
    if scenario_overrides:
        scen = scen.with_overrides(**scenario_overrides)
    if oracle_replan_at is not None and not 1 <= oracle_replan_at <= scen.waypoints:
        raise ConfigError(f"oracle_replan_at: {oracle_replan_at} is not a waypoint of the approach "
                          f"(1..{scen.waypoints})")
    rig_cfg = load_rig(rig)
    with SimWorld(scen, rig_cfg, object_name or scen.object, seed=seed, placement_index=placement_index) as world:
        model = world.object
        metadata = {"object": object_metadata(model.config.name, getattr(model, "source_path", None)),
                    **world.metadata()}
        counts: dict[str, int] = {}
        first = last = None
        steps = scen.waypoints + 1 if world.calibration is None else world.motion.segment_count
        bar = _progress(steps, f"sim {model.config.name}/{scen.name}", progress)
        # No wall-clock flushes: chunk boundaries must depend on the records only (determinism).
        with LogWriter(out, rig=world.rig, metadata=metadata, color_encoding=color_encoding,
                       flush_interval_s=math.inf, background_flush=False) as writer:
            for records in _chunks(world, steps, oracle_replan_at):
                for record in records:
                    writer.write(record)
                    name = type(record).__name__
                    counts[name] = counts.get(name, 0) + 1
                    first = record.stamp_ns if first is None else first
                    last = record.stamp_ns
                    if on_record is not None:
                        on_record(record)
                bar.update(1)
        bar.close()
        summary = SimRunSummary(
            path=str(out), object=model.config.name, scenario=scen.name, seed=int(seed),
            placement_index=placement_index, counts=counts,
            duration_s=(last - first) / 1e9 if first is not None else 0.0,
            goal_error_xy_m=world.goal_error_xy.tolist(), initial_goal_world_m=world.initial_goal.tolist(),
            contact_point_world_m=world.contact_world.tolist(), oracle_replan_at=oracle_replan_at,
        )
        if world.calibration is not None:   # what calibrate-gel-mount needs to know of the block
            mesh_path = Path(out).with_suffix(".object.stl")
            model.mesh.export(mesh_path)
            summary.object_mesh = str(mesh_path)
    summary.wall_s = time.perf_counter() - t0
    log.info("wrote %s: %s in %.1f s", out, counts, summary.wall_s)
    return summary


def _chunks(world, steps: int, oracle_replan_at: int | None):
    """The run's records in chunks: waypoint by waypoint then the touch, or the calibration session."""
    if world.calibration is not None:
        yield from world.calibration_chunks()
        return
    for k in range(1, steps + 1):
        records = world.advance(k) if k < steps else world.touch()
        if k == oracle_replan_at:
            world.replan(world.contact_world, from_waypoint=k)
        yield records


def _progress(total: int, desc: str, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="wp", disable=None if enabled else True, leave=False)
