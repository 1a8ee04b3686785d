"""The calibration session's motion: board views, then touches of the calibration block.

The hand moves to each planned view (``frontends.core.calibration_poses``) and holds still; then it
touches the block's domes, each touch at its own tilt, yaw and place on the gel: descend along the tool
axis, press, hold, lift. The wrist play is redrawn at every camera frame as in the approach, and frozen
while the gel is loaded.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import numpy as np

from vtloc.frontends.core.poses import make_pose, matrix_to_rotvec, rotvec_to_matrix
from vtloc.frontends.core.rig import RigConfig
from vtloc.sim.world.calibration import DOME_RADIUS_M, TouchesConfig, dome_centers_obj
from vtloc.sim.world.motion import NS, SIM_EPOCH_NS, Tick, WristPlay, clock_ticks

MIN_MOVE_S = 0.3


def touch_poses(cfg: TouchesConfig, world_T_obj: np.ndarray, hand_T_gel: np.ndarray, gel_distance_m: float,
                seed: int, gel_aspect: float = 4 / 3) -> list[np.ndarray]:
    """FK hand poses ``standoff_mm`` above the block, one dome touched first in each (the hand tilted away
    from the others, so that it is the lowest), landing on the gel on a ring of half-height ``spread_mm``
    (stretched by the gel's aspect) at a new place each touch, the others toward the gel's centre. Planned
    with the nominal mount ``hand_T_gel``, as a user would."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x70C4]))
    tops = (world_T_obj @ np.c_[dome_centers_obj() + np.array([0.0, 0.0, DOME_RADIUS_M]), np.ones(3)].T).T[:, :3]
    down = np.diag([1.0, -1.0, -1.0])
    out = []
    phase = rng.uniform(0, 2 * math.pi)
    for i in range(cfg.count):
        j = i % len(tops)
        others = np.delete(tops, j, axis=0).mean(axis=0) - tops[j]
        d = np.array([others[0], others[1], 0.0]) / math.hypot(others[0], others[1])
        angle = phase + 2 * math.pi * i / cfg.count + rng.uniform(-0.3, 0.3)
        on_gel = 1e-3 * cfg.spread_mm * np.array([gel_aspect * math.cos(angle), math.sin(angle)])
        # turn the hand about its axis so that the others lie toward the gel's centre, then tilt it
        toward = down.T @ d
        yaw = math.atan2(toward[1], toward[0]) - math.atan2(-on_gel[1], -on_gel[0])
        R0 = down @ rotvec_to_matrix(yaw * np.array([0.0, 0.0, 1.0]))
        tilt = math.radians(cfg.max_tilt_deg) * rng.uniform(0.7, 1.0)
        R = rotvec_to_matrix(tilt * np.cross([0.0, 0.0, -1.0], d)) @ R0
        gel_point = (hand_T_gel @ np.array([on_gel[0], on_gel[1], gel_distance_m, 1.0]))[:3]   # on the gel surface
        out.append(make_pose(R, tops[j] - 1e-3 * cfg.standoff_mm * R[:, 2] - R @ gel_point))
    return out


def _smooth(frac: float) -> float:
    return 0.5 - 0.5 * math.cos(math.pi * frac)


class CalibrationMotion:
    """The session's clock ticks: moves between poses (a smooth speed profile, position and rotation
    together), holds, and touches, on the same clocks as the approach (``motion.ApproachMotion``).

    ``gap_fn(world_T_hand_true)`` is how far the gel must move along the tool axis to meet a surface
    (m, None when nothing is under it), from the world's true geometry."""

    def __init__(self, scenario, rig: RigConfig, views: list[np.ndarray], touches: list[np.ndarray],
                 rng: np.random.Generator, gap_fn: Callable[[np.ndarray], float | None]):
        cal = scenario.calibration
        self.views_cfg, self.touches_cfg = cal.views, cal.touches
        self.views, self.touches = views, touches
        self.gap_fn = gap_fn
        self.play = WristPlay(scenario.play.play_deg, scenario.play.lever_m, scenario.play.drift_deg,
                              scenario.play.drift_length_m, rng)
        self._periods = {"robot": round(NS / scenario.robot_rate_hz),
                         **{f"cam:{c.name}": round(NS / c.rate_hz) for c in rig.cameras},
                         "gel": round(NS / rig.gelsight.rate_hz)}
        self._cams = [c.name for c in rig.cameras]
        self._next = dict.fromkeys(self._periods, 0)
        self._t_ns = 0
        self.pose = views[0] if views else touches[0]
        self.play.draw(0.0)
        self.in_flight_s = 0.0           # the world sets its streams' latest arrival, so holds outlast it
        self.waypoint = 0

    @property
    def segment_count(self) -> int:
        """How many chunks ``segments`` yields."""
        return max(2 * len(self.views) - 1, 0) + 4 * len(self.touches) + 1

    @property
    def stamp_ns(self) -> int:
        return SIM_EPOCH_NS + self._t_ns

    @property
    def current_true(self) -> np.ndarray:
        return self.play.apply(self.pose, self.play.current)

    def segments(self) -> Iterator[list[Tick]]:
        """The whole session, one move or hold at a time."""
        hold = self.views_cfg.hold_s
        for i, T in enumerate(self.views):
            if i > 0:
                yield self._move(T, self.views_cfg.speed_mps)
            yield self._run(round(hold * NS), lambda _f, T=T: T)
            self.waypoint = i + 1
        for T in self.touches:
            yield self._move(T, self.views_cfg.speed_mps)
            yield from self._touch(T)
        yield self._run(round((self.in_flight_s + 0.05) * NS), lambda _f: self.pose)

    def _move(self, target: np.ndarray, speed_mps: float) -> list[Tick]:
        start = self.pose
        rel = matrix_to_rotvec(start[:3, :3].T @ target[:3, :3])
        dp = target[:3, 3] - start[:3, 3]
        # the cosine profile peaks at pi/2 times its mean speed: keep the peak under the caps
        duration = 0.5 * math.pi * max(float(np.linalg.norm(dp)) / speed_mps,
                                       math.degrees(float(np.linalg.norm(rel))) / self.views_cfg.turn_dps)
        duration = max(duration, MIN_MOVE_S)

        def pose_at(frac: float) -> np.ndarray:
            s = _smooth(frac)
            return make_pose(start[:3, :3] @ rotvec_to_matrix(s * rel), start[:3, 3] + s * dp)

        return self._run(round(duration * NS), pose_at)

    def _touch(self, standoff: np.ndarray) -> Iterator[list[Tick]]:
        cfg = self.touches_cfg
        gap = self.gap_fn(self.current_true)
        axis = standoff[:3, 2]
        travel = (gap if gap is not None else 1e-3 * cfg.standoff_mm) + 1e-3 * cfg.press_mm
        bottom = make_pose(standoff[:3, :3], standoff[:3, 3] + travel * axis)
        self.play.frozen = True          # the wrist is loaded from first contact to the lift-off
        down = round(travel / cfg.speed_mps * NS)
        yield self._run(down, lambda f: make_pose(standoff[:3, :3], standoff[:3, 3] + f * travel * axis), gel=True)
        yield self._run(round((cfg.hold_s + self.in_flight_s) * NS), lambda _f: bottom, gel=True)
        yield self._run(down, lambda f: make_pose(standoff[:3, :3], bottom[:3, 3] - f * travel * axis), gel=True)
        self.play.frozen = False

    def _run(self, duration_ns: int, pose_at: Callable[[float], np.ndarray], gel: bool = False) -> list[Tick]:
        """Ticks on every clock's grid in (t0, t0 + duration]; the GelSight only when ``gel``."""
        t0, t1 = self._t_ns, self._t_ns + duration_ns
        events = clock_ticks(self._next, self._periods, t0, t1, silent=() if gel else ("gel",))
        ticks = []
        for t in sorted(events):
            names = events[t]
            fk = pose_at((t - t0) / duration_ns if duration_ns > 0 else 1.0)
            cams = tuple(n for n in self._cams if f"cam:{n}" in names)
            if cams:
                self.play.draw(0.0)
            ticks.append(Tick(SIM_EPOCH_NS + t, fk, self.play.apply(fk, self.play.current), robot="robot" in names,
                              cameras=cams, gelsight="gel" in names, play_rotvec=self.play.current.copy()))
        self._t_ns = t1
        self.pose = pose_at(1.0)
        return ticks
