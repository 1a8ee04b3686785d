"""Hand poses for a hand-eye calibration session: the cameras view a board on the table from varied
orientations, with the hand's position kept compact.

A hand-eye calibration needs rotations about at least two axes, and is hurt by anything that moves with
the hand's position: the arm's absolute kinematic error is a smooth field over the workspace, and a view
set whose positions follow its orientations (orbiting the board) turns that field's gradient straight
into a hand-eye translation error. So the hand turns about its own axis (yaw, free: the TCP stays put)
and tilts about a pivot only ``pivot_m`` in front of the TCP, and the distance varies a little. Each pose
is kept only if every camera sees at least ``min_visible`` of the board's corners (nominal pinhole, a
5 % margin), and the poses are ordered as a short tour, so that the moves between them turn the hand by
some tens of degrees (what the latency calibration needs) without long travel.

Used by the simulator's calibration scenario and by ``vtloc run --calibration-poses``; the robot
session checks each pose against the workspace box before it moves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vtloc.frontends.core.errors import ConfigError
from vtloc.frontends.core.poses import inverse, make_pose, rotation_angle, rotvec_to_matrix
from vtloc.frontends.core.rig import RigConfig

GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
MAX_TRIES = 40          # candidate draws per pose before the plan gives up


@dataclass(frozen=True)
class ViewPlan:
    """How the board views are drawn."""

    count: int = 20
    distance_m: tuple[float, float] = (0.26, 0.32)   # TCP height above the board
    max_tilt_deg: float = 20.0
    min_tilt_deg: float = 6.0
    max_yaw_deg: float = 60.0
    pivot_m: float = 0.1              # the tilts turn the hand about this point in front of the TCP
    min_visible: float = 0.6          # of the board's corners, in every camera

    def __post_init__(self):
        if self.count < 1:
            raise ConfigError(f"views.count: need at least 1 pose, got {self.count}")
        lo, hi = self.distance_m
        if not 0.05 <= lo <= hi <= 1.5:
            raise ConfigError(f"views.distance_m: need 0.05 <= min <= max <= 1.5 m, got {list(self.distance_m)}")
        if not 0 <= self.min_tilt_deg <= self.max_tilt_deg <= 60:
            raise ConfigError("views.min_tilt_deg/max_tilt_deg: need 0 <= min <= max <= 60 degrees")
        if not 0 <= self.max_yaw_deg <= 180:
            raise ConfigError(f"views.max_yaw_deg: must be in [0, 180], got {self.max_yaw_deg}")
        if not 0 < self.min_visible <= 1:
            raise ConfigError(f"views.min_visible: must be in (0, 1], got {self.min_visible}")


def visible_share(world_T_cam: np.ndarray, cam, points_world: np.ndarray, margin: float = 0.05) -> float:
    """The share of world points in front of a camera and inside its image (nominal pinhole)."""
    p = (inverse(world_T_cam) @ np.c_[points_world, np.ones(len(points_world))].T).T[:, :3]
    front = p[:, 2] > 0.02
    uv = cam.project(np.where(front[:, None], p, 1.0))
    mx, my = margin * cam.width, margin * cam.height
    inside = front & (uv[:, 0] >= mx) & (uv[:, 0] <= cam.width - mx) & (uv[:, 1] >= my) & (uv[:, 1] <= cam.height - my)
    return float(inside.mean())


def _candidate(world_T_board: np.ndarray, center_board: np.ndarray, plan: ViewPlan, u: np.ndarray) -> np.ndarray:
    """The hand pose for draws u ∈ [0, 1)^4: yaw, tilt, tilt azimuth, distance."""
    board_R = world_T_board[:3, :3]
    down = board_R[:, 2]                                 # into the board
    center = world_T_board[:3, :3] @ center_board + world_T_board[:3, 3]
    lo, hi = plan.distance_m
    distance = lo + u[3] * (hi - lo)
    # straight above the centre, hand z into the board, hand x along the board's x, then the hand's own yaw
    R0 = board_R @ rotvec_to_matrix(np.radians(plan.max_yaw_deg) * (2 * u[0] - 1) * np.array([0.0, 0.0, 1.0]))
    p0 = center - distance * down
    tilt = np.radians(plan.min_tilt_deg + u[1] * (plan.max_tilt_deg - plan.min_tilt_deg))
    azimuth = 2 * np.pi * u[2]
    axis = board_R @ np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
    R_tilt = rotvec_to_matrix(tilt * axis)
    pivot = p0 + plan.pivot_m * down
    return make_pose(R_tilt @ R0, pivot + R_tilt @ (p0 - pivot))


def plan_board_views(world_T_board: np.ndarray, board_size_m: tuple[float, float], corners_board: np.ndarray,
                     rig: RigConfig, plan: ViewPlan = ViewPlan(), seed: int = 0,
                     cameras: tuple[str, ...] | None = None) -> list[np.ndarray]:
    """``plan.count`` hand poses (``world_T_hand``) viewing the board, ordered as a tour.

    ``world_T_board``: the board frame (z into the board); ``corners_board``: its corners (N×3, board
    frame), which each camera (``cameras``, default all) must see enough of. A ConfigError says why
    when no pose passes (the board too far, too small, or out of the cameras' view)."""
    names = cameras or tuple(c.name for c in rig.cameras)
    cams = [rig.camera(n) for n in names]
    corners_world = (world_T_board @ np.c_[corners_board, np.ones(len(corners_board))].T).T[:, :3]
    center_board = np.array([board_size_m[0] / 2, board_size_m[1] / 2, 0.0])
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xB0A2]))
    offsets = rng.random(4)
    poses: list[np.ndarray] = []
    for i in range(plan.count):
        for attempt in range(MAX_TRIES):
            # a low-discrepancy draw first (spread orientations), random ones if it fails
            if attempt == 0:
                k = i + 1
                u = np.mod(offsets + np.array([k * GOLDEN, k * GOLDEN**2, k * GOLDEN**3, k * GOLDEN**4]), 1.0)
            else:
                u = rng.random(4)
            T = _candidate(world_T_board, center_board, plan, u)
            if all(visible_share(T @ c.hand_T_cam.matrix(), c, corners_world) >= plan.min_visible for c in cams):
                poses.append(T)
                break
        else:
            raise ConfigError(f"calibration poses: no pose {i + 1} found in which every camera ({', '.join(names)}) "
                              f"sees {plan.min_visible:.0%} of the board; bring the hand closer "
                              f"(distance_m {list(plan.distance_m)}) or reduce the tilts")
    return _tour(poses)


def _step(a: np.ndarray, b: np.ndarray) -> float:
    """The cost of a move: its turn (rad) plus its travel (m, weighted as 0.2 rad per cm)."""
    return rotation_angle(a[:3, :3].T @ b[:3, :3]) + 20.0 * float(np.linalg.norm(a[:3, 3] - b[:3, 3]))


def _tour(poses: list[np.ndarray]) -> list[np.ndarray]:
    """Nearest-neighbour order by turn angle (plus travel), starting from the first pose."""
    left = list(range(1, len(poses)))
    order = [0]
    while left:
        nxt = min(left, key=lambda j, last=poses[order[-1]]: _step(last, poses[j]))
        order.append(nxt)
        left.remove(nxt)
    return [poses[i] for i in order]
