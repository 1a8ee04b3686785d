"""The paper's last visual estimate, the prior of the ``sequential`` mode's touch.

The paper ran its frontends in sequence: the edge-based pose (its own sparse-then-dense method, from the
coarse step) gave the last visual estimate, and the tactile alignment refined it from there. Its vision
was good to about ±1.5 cm, and from such a prior a featureless touch could slide the pose by centimetres
(its Table II). Aligning the sequential touch from vtloc's fused vision instead (0.4 mm) hid that failure.

``PaperVision`` keeps the latest few edge frames whose improved solve converged (or, with the paper's edge
frontend, whose paper solve was already run: ``offer(frame, solved)``), and at the first touch runs
``frontends.edges.paper.solve`` on them, the RGB-D camera's (the paper's) newest first, until one passes
the method's own quality gate (at most ``MAX_SOLVES``: each costs about 2 s; a solve already run is
reused). The result is the object in the world through that frame's forward kinematics, with no fusion
and no other frame, and the method's fixed covariance.
"""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass

import numpy as np

from vtloc.frontends.edges.images import EdgeImage

log = logging.getLogger(__name__)

PAPER_CAMERA = "rgbd"    # the paper's edge poses came from its RGB-D camera
KEPT_PER_CAMERA = 3      # recent frames kept per camera
MAX_SOLVES = 3           # frames tried at the touch before giving up


@dataclass
class EdgeFrame:
    """What the paper's edge solve needs of one camera frame."""

    stamp_ns: int
    camera: str
    edges: EdgeImage
    K: np.ndarray
    depth_m: np.ndarray | None
    up_cam: np.ndarray
    range_m: float
    world_T_cam: np.ndarray


@dataclass
class PaperVisionResult:
    world_T_obj: np.ndarray | None   # None when the solve failed or no frame was kept
    cov: np.ndarray | None           # 6×6, right tangent of the object: the method's fixed one (it has none)
    stamp_ns: int | None
    camera: str | None
    reason: str = ""                 # why it failed, or which newer frames failed before it
    solve_ms: float = 0.0            # all tries together

    def as_dict(self) -> dict:
        return {"valid": self.world_T_obj is not None, "stamp_ns": self.stamp_ns, "camera": self.camera,
                "reason": self.reason, "solve_ms": self.solve_ms}


class PaperVision:
    """Recent usable edge frames, and the paper's edge pose on the newest that passes (solved once, on demand)."""

    def __init__(self, edge_model):
        self.edge_model = edge_model
        self._frames: dict[str, deque[EdgeFrame]] = {}
        self._solved: dict[tuple[str, int], object] = {}      # (camera, stamp) -> the paper's CamPose
        self._result: PaperVisionResult | None = None

    def offer(self, frame: EdgeFrame, solved=None) -> None:
        """Keep ``frame`` among its camera's recent ones (until the estimate is taken); ``solved``: the
        paper's ``CamPose`` on it, when already run."""
        if self._result is not None:
            return   # the estimate was taken at the first touch; later frames do not change it
        kept = self._frames.setdefault(frame.camera, deque(maxlen=KEPT_PER_CAMERA))
        if len(kept) == kept.maxlen:
            self._solved.pop((kept[0].camera, kept[0].stamp_ns), None)
        kept.append(frame)
        if solved is not None:
            self._solved[(frame.camera, frame.stamp_ns)] = solved

    def candidates(self) -> list[EdgeFrame]:
        """The frames in the order they are tried: the RGB-D camera's newest first, then the others'."""
        order = sorted(self._frames, key=lambda cam: cam != PAPER_CAMERA)
        return [f for cam in order for f in reversed(self._frames[cam])]

    def estimate(self) -> PaperVisionResult:
        """The paper's ``world_T_obj`` from the kept frames; solved at the first call, then cached."""
        if self._result is None:
            self._result = self._solve()
        return self._result

    @property
    def result(self) -> PaperVisionResult | None:
        """The estimate if it was taken (at the first touch), else None."""
        return self._result

    def _solve(self) -> PaperVisionResult:
        from vtloc.frontends.edges.paper import fixed_covariance, solve

        tried = self.candidates()[:MAX_SOLVES]
        if not tried:
            return PaperVisionResult(None, None, None, None, "no edge frame was kept before the touch")
        reasons, total_ms = [], 0.0
        for f in tried:
            pose = self._solved.get((f.camera, f.stamp_ns))
            if pose is None:
                result = solve(f.edges, f.K, self.edge_model, depth_m=f.depth_m, up_cam=f.up_cam,
                               default_depth_m=f.range_m, stamp_ns=f.stamp_ns, camera_id=f.camera)
                total_ms += result.solve_ms
                pose = result.pose
            if pose.converged:
                log.info("the paper's edge pose on %s at %.2f m (try %d)", f.camera, f.range_m, len(reasons) + 1)
                # CamPose's covariance is in the object's right tangent, which world_T_cam does not move;
                # the sequence carries the method's own fixed one
                return PaperVisionResult(f.world_T_cam @ pose.cam_T_obj, fixed_covariance(pose.cam_T_obj),
                                         f.stamp_ns, f.camera, "; ".join(reasons), total_ms)
            reasons.append(f"{f.camera} at {f.stamp_ns}: {pose.reason or 'did not converge'}")
            log.info("the paper's edge pose failed on %s", reasons[-1])
        return PaperVisionResult(None, None, tried[0].stamp_ns, tried[0].camera, "; ".join(reasons), total_ms)
