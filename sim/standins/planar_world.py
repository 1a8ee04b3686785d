"""A light stand-in for the synthetic world in POE and servo benches: the sim's approach motion and wrist
play (``vtloc.sim.world.motion.ApproachMotion``) over an exactly rendered textured table plane.

It speaks the same protocol as ``vtloc.sim.world.world.SimWorld`` where the servo loop needs it:
``advance(to_waypoint) -> records``, ``replan(goal_world_xyz, from_waypoint=k)``, ``waypoint`` and
``n_waypoints``, plus ``target_world_xyz`` (the true contact point) for the oracle target observer. There
is no object mesh: the contact point is a point of the table, so the frames are exact planar homographies
of one texture (``frontends.poe_synthetic``), which makes the true POE of every pair known. Cameras are
rendered undistorted (pinhole with the rig's K) and with the scenario's Gaussian pixel noise. Frames are
rendered only while ``tracking`` is on, which is all the servo schedule needs.
"""

from __future__ import annotations

import logging

import numpy as np

from vtloc.frontends.core.records import CameraFrame, GroundTruth, RobotState
from vtloc.frontends.core.rig import RigConfig
from vtloc.sim.standins.poe_flow import PlanarScene, noise_texture

log = logging.getLogger(__name__)


class PlanarServoWorld:
    def __init__(self, scenario, rig: RigConfig, target_world_xyz, goal_error_xy, seed: int = 0,
                 cameras: tuple[str, ...] | None = None, texture_px: int = 4096):
        from vtloc.sim.world.motion import ApproachMotion

        self.scenario = scenario
        self.rig = rig
        self.target_world_xyz = np.asarray(target_world_xyz, dtype=np.float64)
        self.initial_goal = self.target_world_xyz + np.array([*np.asarray(goal_error_xy, float), 0.0])
        rng = np.random.default_rng(seed)
        self.motion = ApproachMotion(scenario, rig, self.initial_goal, rng)
        table = scenario.table
        extent = 1.5 * max(table.size_m)                 # the wide camera sees past the table edge at 1 m
        self.scene = PlanarScene(noise_texture(texture_px, table.texture_seed), extent, table.center_m, table.z_m)
        self.cameras = [c for c in rig.cameras if cameras is None or c.name in cameras]
        self._noise_rng = np.random.default_rng(seed + 10_000)
        self.noise_dn = float(scenario.camera_noise.rgb_noise_dn)
        self.tracking = False

    @property
    def waypoint(self) -> int:
        return self.motion.waypoint

    @property
    def n_waypoints(self) -> int:
        return self.motion.n_waypoints

    def replan(self, goal_world_xyz, from_waypoint: int | None = None) -> None:
        self.motion.replan(goal_world_xyz, from_waypoint)

    def render(self, cam, world_T_hand_true: np.ndarray, stamp_ns: int) -> CameraFrame:
        world_T_cam = world_T_hand_true @ cam.hand_T_cam.matrix()
        rgb = self.scene.render(cam.K, world_T_cam, cam.width, cam.height)
        if self.noise_dn > 0:
            noisy = rgb[:, :, :1].astype(np.float32) + self._noise_rng.normal(0, self.noise_dn, (*rgb.shape[:2], 1))
            rgb = np.repeat(np.clip(np.round(noisy), 0, 255).astype(np.uint8), 3, axis=2)
        return CameraFrame(stamp_ns, cam.name, rgb)

    def advance(self, to_waypoint: int) -> list:
        """Records up to ``to_waypoint``: robot states (FK), ground truth and, while tracking, camera frames."""
        records = []
        for tick in self.motion.advance(to_waypoint):
            if tick.robot or tick.cameras:
                records.append(RobotState(tick.stamp_ns, tick.world_T_hand_fk))
                records.append(GroundTruth(tick.stamp_ns, np.eye(4), tick.world_T_hand_true))
            if self.tracking:
                records += [self.render(c, tick.world_T_hand_true, tick.stamp_ns)
                            for c in self.cameras if c.name in tick.cameras]
        return records

    def final_position(self) -> np.ndarray:
        """The true TCP position now (with play)."""
        return self.motion.current_true[:3, 3].copy()
