"""The hand's motion in the synthetic world: the planned 100-waypoint approach, replanning, and wrist play.

Forward kinematics follows the plan exactly. The true hand pose is the FK pose composed with a small
rotation about the wrist centre, ``lever_m`` behind the TCP along the hand z axis, redrawn at every
camera frame. Robot states carry the FK pose only; ground truth carries the true one.

The motion is a list of clock ticks on one integer-nanosecond sim clock that starts at a fixed epoch,
so that a run is reproducible to the byte. Robot ticks come at ``robot_rate_hz``, camera ticks at each
camera's ``rate_hz`` and GelSight ticks at the GelSight rate while touching.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from vtloc.frontends.core.errors import ConfigError
from vtloc.frontends.core.poses import make_pose, rotvec_to_matrix, vertical_hand_pose
from vtloc.frontends.core.rig import RigConfig
from vtloc.sim.world.scenario import ScenarioConfig

log = logging.getLogger(__name__)

SIM_EPOCH_NS = 1_767_225_600 * 1_000_000_000   # 2026-01-01T00:00:00Z: sim time zero, fixed for determinism
NS = 1_000_000_000

@dataclass
class Tick:
    """One instant of the sim clock and what happens at it."""

    stamp_ns: int
    world_T_hand_fk: np.ndarray
    world_T_hand_true: np.ndarray
    robot: bool = False                  # a robot state is due
    cameras: tuple[str, ...] = ()        # these cameras take a frame
    gelsight: bool = False               # the GelSight takes a frame
    play_rotvec: np.ndarray | None = None  # the wrist play (hand frame, rad) in world_T_hand_true


class WristPlay:
    """Per-frame rotation jitter plus an optional Ornstein-Uhlenbeck drift, both about the wrist centre."""

    def __init__(self, play_deg: float, lever_m: float, drift_deg: float, drift_length_m: float,
                 rng: np.random.Generator):
        self.sigma = np.deg2rad(play_deg)
        self.drift_sigma = np.deg2rad(drift_deg)
        self.drift_length_m = drift_length_m
        self.rng = rng
        self._wrist = make_pose(t=(0.0, 0.0, -lever_m))     # hand_T_wrist
        self._hand_from_wrist = np.linalg.inv(self._wrist)
        self._drift = self.drift_sigma * rng.standard_normal(3) if self.drift_sigma > 0 else np.zeros(3)
        self.current = np.zeros(3)
        self.frozen = False

    def draw(self, travel_m: float) -> np.ndarray:
        """A new play rotation vector (rad, hand frame) after ``travel_m`` of hand travel since the last."""
        if self.frozen:
            return self.current
        jitter = self.sigma * self.rng.standard_normal(3) if self.sigma > 0 else np.zeros(3)
        if self.drift_sigma > 0:
            a = np.exp(-travel_m / self.drift_length_m)
            self._drift = a * self._drift + np.sqrt(1 - a * a) * self.drift_sigma * self.rng.standard_normal(3)
        self.current = jitter + self._drift
        return self.current

    def apply(self, world_T_hand_fk: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
        """The true hand pose: FK composed with the play rotation about the wrist centre."""
        if not np.any(rotvec):
            return np.array(world_T_hand_fk, dtype=np.float64)   # no play: exactly FK, no round-off
        play = make_pose(rotvec_to_matrix(rotvec))
        return world_T_hand_fk @ self._wrist @ play @ self._hand_from_wrist


def clock_ticks(next_ns: dict[str, int], clocks: dict[str, int], t0_ns: int, t1_ns: int,
                silent: tuple[str, ...] = ()) -> dict[int, set[str]]:
    """The ticks in (t0, t1] (t = 0 too at the very start) of each clock on its own grid, by time: which
    clocks tick then. ``next_ns`` (each clock's next tick) advances past t1; ``silent`` clocks advance
    without ticking."""
    events: dict[int, set[str]] = {}
    for name, period in clocks.items():
        t = next_ns[name]
        while t <= t1_ns:
            if (t > t0_ns or (t == 0 and t0_ns == 0)) and name not in silent:
                events.setdefault(t, set()).add(name)
            t += period
        next_ns[name] = t
    return events


class ApproachMotion:
    """The planned approach toward a goal, executed waypoint by waypoint, with replanning.

    Waypoint 0 is the start pose ``start_height_m`` above the goal; waypoint N (``scenario.waypoints``)
    lies ``touch.standoff_mm`` above it. The hand moves at ``hand_speed_mps`` along straight segments.
    """

    def __init__(self, scenario: ScenarioConfig, rig: RigConfig, goal_world_xyz, rng: np.random.Generator):
        self.scenario = scenario
        self.n_waypoints = scenario.waypoints
        self.speed = scenario.hand_speed_mps
        self.play = WristPlay(scenario.play.play_deg, scenario.play.lever_m, scenario.play.drift_deg,
                              scenario.play.drift_length_m, rng)
        self._robot_period = round(NS / scenario.robot_rate_hz)
        self._cam_periods = {c.name: round(NS / c.rate_hz) for c in rig.cameras}
        self._gel_period = round(NS / rig.gelsight.rate_hz)
        self._t_ns = 0                       # relative to SIM_EPOCH_NS
        self._next = {"robot": 0, **{f"cam:{n}": 0 for n in self._cam_periods}, "gel": 0}
        self._travel_m = 0.0
        self._travel_at_play = 0.0
        goal = np.asarray(goal_world_xyz, dtype=np.float64)
        self.start = goal + np.array([0.0, 0.0, scenario.start_height_m])
        self.waypoint = 0
        self.positions = self._line(self.start, self._end_for(goal), 0)
        self.goal = goal
        self.position = self.start.copy()
        play0 = self.play.draw(0.0)
        self.current_fk = vertical_hand_pose(self.position)
        self.current_true = self.play.apply(self.current_fk, play0)

    # --- planning -------------------------------------------------------------------------------------
    def _end_for(self, goal: np.ndarray) -> np.ndarray:
        return goal + np.array([0.0, 0.0, self.scenario.touch.standoff_mm / 1000.0])

    def _line(self, p_from: np.ndarray, p_to: np.ndarray, k: int) -> np.ndarray:
        """Waypoints k..N evenly spaced from p_from to p_to (earlier rows are filled by the caller)."""
        out = np.zeros((self.n_waypoints + 1, 3))
        s = (np.arange(k, self.n_waypoints + 1) - k) / (self.n_waypoints - k)
        out[k:] = p_from + s[:, None] * (p_to - p_from)
        return out

    def replan(self, goal_world_xyz, from_waypoint: int | None = None) -> None:
        """Aim the remaining waypoints (after ``from_waypoint``, default: the current one) at a new goal."""
        k = self.waypoint if from_waypoint is None else int(from_waypoint)
        if not self.waypoint <= k < self.n_waypoints:
            raise ConfigError(
                f"replan: from_waypoint {k} must lie in [{self.waypoint}, {self.n_waypoints - 1}] "
                f"(the hand is at waypoint {self.waypoint})"
            )
        goal = np.asarray(goal_world_xyz, dtype=np.float64)
        if goal.shape != (3,) or not np.all(np.isfinite(goal)):
            raise ConfigError(f"replan: goal_world_xyz must be 3 finite values, got {goal_world_xyz!r}")
        new = self._line(self.positions[k], self._end_for(goal), k)
        new[:k] = self.positions[:k]
        self.positions = new
        self.goal = goal
        log.debug("replanned from waypoint %d toward %s", k, goal.tolist())

    # --- execution ------------------------------------------------------------------------------------
    @property
    def stamp_ns(self) -> int:
        return SIM_EPOCH_NS + self._t_ns

    def advance(self, to_waypoint: int) -> list[Tick]:
        """Move along the plan to ``to_waypoint``; the ticks on the way, in stamp order."""
        to_waypoint = int(to_waypoint)
        if not self.waypoint <= to_waypoint <= self.n_waypoints:
            raise ConfigError(
                f"advance: to_waypoint {to_waypoint} must lie in [{self.waypoint}, {self.n_waypoints}]"
            )
        ticks: list[Tick] = []
        for k in range(self.waypoint, to_waypoint):
            ticks += self._segment(self.positions[k + 1], self._segment_speed(self.positions[k + 1]), gelsight=False)
            self.waypoint = k + 1
        return ticks

    def _segment_speed(self, p_to: np.ndarray) -> float:
        """The hand speed on the segment to ``p_to``: the scenario's, modulated along the travel."""
        a = self.scenario.speed_modulation
        if a == 0:
            return self.speed
        mid = self._travel_m + 0.5 * float(np.linalg.norm(p_to - self.position))
        return self.speed * (1.0 + a * np.sin(2 * np.pi * mid / self.scenario.speed_modulation_period_m))

    def move_to(self, position, speed_mps: float, gelsight: bool = False) -> list[Tick]:
        """A straight move off the plan (the touch), with GelSight ticks when asked."""
        return self._segment(np.asarray(position, dtype=np.float64), speed_mps, gelsight)

    def hold(self, duration_s: float, gelsight: bool = False) -> list[Tick]:
        """Stay in place for ``duration_s`` (the clocks keep ticking)."""
        return self._segment(self.position, 0.0, gelsight, duration_ns=round(duration_s * NS))

    def _segment(self, p_to: np.ndarray, speed: float, gelsight: bool, duration_ns: int | None = None):
        p_from = self.position
        length = float(np.linalg.norm(p_to - p_from))
        if duration_ns is None:
            duration_ns = round(length / speed * NS)
        t0, t1 = self._t_ns, self._t_ns + duration_ns
        clocks = {"robot": self._robot_period, **{f"cam:{n}": p for n, p in self._cam_periods.items()}}
        if gelsight:
            clocks["gel"] = self._gel_period
        else:   # the GelSight clock resumes on its own grid when it is next used
            self._next["gel"] = -(-t1 // self._gel_period) * self._gel_period
        events = clock_ticks(self._next, clocks, t0, t1)
        ticks = []
        for t in sorted(events):
            names = events[t]
            frac = (t - t0) / duration_ns if duration_ns > 0 else 1.0
            position = p_from + frac * (p_to - p_from)
            fk = vertical_hand_pose(position)
            cams = tuple(n for n in self._cam_periods if f"cam:{n}" in names)
            if cams:   # the play changes from camera frame to camera frame
                travel = self._travel_m + frac * length
                self.play.draw(travel - self._travel_at_play)
                self._travel_at_play = travel
            true = self.play.apply(fk, self.play.current)
            ticks.append(Tick(SIM_EPOCH_NS + t, fk, true, robot="robot" in names, cameras=cams,
                              gelsight="gel" in names, play_rotvec=self.play.current.copy()))
        self._t_ns = t1
        self._travel_m += length
        self.position = p_to.copy()
        self.current_fk = vertical_hand_pose(self.position)
        self.current_true = self.play.apply(self.current_fk, self.play.current)
        return ticks
