"""The paper's edge pose as a source of camera-pose factors (the ``edges: paper`` frontend).

The paper's sparse-then-dense gradient descent (``frontends.edges.paper``) renders the mesh at every probe:
about 2 s a solve on two cores, against the improved solver's tens of ms. It cannot run every 3 cm on
every camera, so it runs at the rate its cost allows: on the paper's own camera (the RGB-D one), every
``paper_edge_every_m`` of camera travel inside the usable range, and on that camera's last frame before
the touch (the closest view, which the paper's sequence used), solved when the touch comes.

Each solve starts from the method's own coarse step (it takes no prior, so there is no half-turn retry:
its dense cost picks between θ and θ + π) and carries the honest covariance of its final cost's curvature
(``PaperSettings(covariance="curvature")``); a solve whose curvature observes fewer than three directions
is dropped with the reason. ``PaperEdges`` only schedules and solves; the pipeline screens the solves
and gives them to the estimators as it does the improved ones.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from vtloc.frontends.core.records import CameraFrame
from vtloc.fusion.pipeline.paper_vision import PAPER_CAMERA

log = logging.getLogger(__name__)


@dataclass
class PendingFrame:
    """A frame of the paper's camera that may still be solved (the latest before the touch)."""

    frame: CameraFrame
    world_T_cam: np.ndarray
    range_m: float
    solved: bool = False


class PaperEdges:
    """When the paper's edge pose runs, and the solve itself."""

    def __init__(self, edge_model, every_m: float, camera: str = PAPER_CAMERA):
        self.edge_model = edge_model
        self.every_m = float(every_m)
        self.camera = camera
        self._solved_at: np.ndarray | None = None     # camera position of the last scheduled solve
        self._latest: PendingFrame | None = None
        self.solves: list[dict] = []                  # what each solve claimed (diagnostics)

    def offer(self, frame: CameraFrame, world_T_cam: np.ndarray, range_m: float) -> PendingFrame | None:
        """Take a frame inside the usable range; returns it when a solve is due on it now."""
        if frame.camera_id != self.camera:
            return None
        pending = PendingFrame(frame, world_T_cam.copy(), float(range_m))
        self._latest = pending
        position = world_T_cam[:3, 3]
        if self._solved_at is not None and np.linalg.norm(position - self._solved_at) < self.every_m:
            return None
        self._solved_at = position.copy()
        return pending

    def take_last(self) -> PendingFrame | None:
        """The latest frame, once, if it was not solved yet (at the touch, or at the end of the run)."""
        pending, self._latest = self._latest, None
        if pending is None or pending.solved:
            return None
        return pending

    def solve(self, edges, cam, depth_m, up_cam, pending: PendingFrame):
        """The paper's solve with its curvature covariance (``frontends.edges.paper.solve``'s result)."""
        from vtloc.frontends.edges.paper import PaperSettings, solve

        pending.solved = True
        result = solve(edges, cam.K, self.edge_model, depth_m=depth_m, up_cam=up_cam,
                       default_depth_m=pending.range_m, settings=PaperSettings(covariance="curvature"),
                       stamp_ns=int(pending.frame.stamp_ns), camera_id=cam.name)
        record = {"stamp_ns": int(pending.frame.stamp_ns), "range_m": pending.range_m,
                  "converged": bool(result.pose.converged), "reason": result.pose.reason,
                  "solve_ms": result.solve_ms}
        if result.curvature is not None:
            record["curvature"] = result.curvature.as_dict()
        self.solves.append(record)
        if not result.pose.converged:
            log.info("the paper's edge pose at %.2f m gave no factor: %s", pending.range_m, result.pose.reason)
        return result
