"""Simulated cameras and GelSight for the online path.

The online session drives a robot (the controller simulator, through the real ur-rtde client) and needs
sensor frames of what the hand really sees. ``OnlineSensors`` renders a ``SimWorld``'s scene at a true
hand pose given from outside (the simulator's true-pose feed), at each camera's configured rate.
"""

from __future__ import annotations

import numpy as np

from vtloc.frontends.core.records import CameraFrame, GelSightFrame, GelSightTruth
from vtloc.sim.world.world import SimWorld


class OnlineSensors:
    """Frames of a sim world's rig at externally given true hand poses, paced by each sensor's rate."""

    def __init__(self, world: SimWorld):
        self.world = world
        self._due_ns = {cam.name: 0 for cam in world.rig.cameras}
        self._period_ns = {cam.name: int(1e9 / cam.rate_hz) for cam in world.rig.cameras}
        self._gel_due_ns = 0
        self._gel_period_ns = int(1e9 / world.rig.gelsight.rate_hz)

    def camera_frames(self, world_T_hand_true: np.ndarray, stamp_ns: int) -> list[CameraFrame]:
        """A frame from every camera whose next frame is due at ``stamp_ns``."""
        out = []
        for name, synth in self.world._cameras.items():
            if stamp_ns >= self._due_ns[name]:
                self._due_ns[name] = stamp_ns + self._period_ns[name]
                out.append(synth.render(self.world.camera_pose(name, world_T_hand_true), stamp_ns))
        return out

    def gelsight_due(self, stamp_ns: int) -> bool:
        return stamp_ns >= self._gel_due_ns

    def gelsight(self, world_T_hand_true: np.ndarray, stamp_ns: int) -> tuple[GelSightFrame, GelSightTruth]:
        """The GelSight frame (and its truth) at a true hand pose: the gel is pressed wherever the surface
        passes the gel plane."""
        self._gel_due_ns = stamp_ns + self._gel_period_ns
        sim = self.world._gelsight_sim()
        return sim.render(self.world.touch_mesh(), self.world.gel_T_obj(world_T_hand_true), stamp_ns)
