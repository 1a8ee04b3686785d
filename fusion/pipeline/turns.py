"""Half-turn ambiguity of edge poses about the object's vertical axis.

An outline can fit almost as well turned by π: a long, nearly symmetric one (the box cutter), or a
square one (the circuit board). Agreeing edge solves can all pick the wrong half, and the estimate then
stays on it, so the pipeline also solves from the turned pose on the same image:
- at first trust, a turned solve that fits clearly better (``cost_ratio``) replaces the agreed pose;
- closer in, where the outline's details show, the evidence is summed over views, and the estimate is
  re-seeded turned (``Pipeline._reseed``) once it passes the same ratio (``TurnCheck.vote``).

Quarter turns of square outlines were tried here and dropped: on the circuit board's views the edge
costs preferred a wrong quarter turn as often as the right one. The touch tells them apart instead
(``outline_turns`` lists the turns the outline cannot tell; ``clearly_best_turn`` picks one from the
alignments of a touch from each, and the pipeline re-seeds the estimate on it).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable

import cv2
import numpy as np

from vtloc.frontends.core.measurements import CamPose
from vtloc.frontends.core.poses import pose_distance_m_rad
from vtloc.fusion.pipeline.screen import implausible

log = logging.getLogger(__name__)

MAX_CHECK_EVIDENCE = 0.05   # one check counts as a fit at most 5 % better or worse (a bad solve of the
                            # pose itself would otherwise decide alone)

SolveFrom = Callable[[np.ndarray], CamPose]   # an edge solve on one image from a prior cam_T_obj


_QUARTER_COS_SIN = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))   # exact, for 0..3 quarter turns


def vertical_turn(centroid_obj: np.ndarray, quarters: int) -> np.ndarray:
    """``obj_T_obj'``: ``quarters`` quarter turns about the vertical (obj z) axis through the centroid."""
    c, s = _QUARTER_COS_SIN[quarters % 4]
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    p = np.array([centroid_obj[0], centroid_obj[1], 0.0])
    T[:3, 3] = p - T[:3, :3] @ p
    return T


def vertical_flip(centroid_obj: np.ndarray) -> np.ndarray:
    """``obj_T_obj'``: a half turn about the vertical (obj z) axis through the centroid."""
    return vertical_turn(centroid_obj, 2)


OUTLINE_PX = 256            # the top-down silhouette's raster for ``outline_turns``
OUTLINE_MIN_IOU = 0.9       # a turn whose silhouette overlaps the unturned one this much is ambiguous


def outline_turns(mesh, min_iou: float = OUTLINE_MIN_IOU, px: int = OUTLINE_PX) -> list[np.ndarray]:
    """The quarter, half and three-quarter turns about the vertical axis through the centroid that map the
    object's silhouette seen from above onto itself (intersection over union at least ``min_iou``): the
    turns an outline cannot tell, which a square part has three of and a long near-symmetric one one."""
    v = np.asarray(mesh.vertices, dtype=np.float64)[:, :2] - np.asarray(mesh.centroid)[:2]
    radius = float(np.abs(v).max()) if len(v) else 0.0
    if radius <= 0:
        return []
    uv = np.round((v / radius * 0.5 + 0.5) * (px - 1)).astype(np.int32)   # the centroid at the raster's centre
    mask = np.zeros((px, px), np.uint8)
    cv2.fillPoly(mask, list(uv[np.asarray(mesh.faces)]), 1)
    area = float(mask.sum())
    turns = []
    for k in (1, 2, 3):
        turned = np.rot90(mask, k)
        iou = float(np.logical_and(mask, turned).sum()) / max(1.0, float(np.logical_or(mask, turned).sum()))
        if area > 0 and iou >= min_iou:
            turns.append(vertical_turn(mesh.centroid, k))
    return turns


def _squarish(mesh, min_ratio: float = 0.8) -> bool:
    """Whether a quarter turn can map the silhouette onto itself at all: it swaps the extents along x and
    y about the centroid, so they must be alike (a cheap test before ``outline_turns``'s raster)."""
    v = np.abs(np.asarray(mesh.vertices, dtype=np.float64)[:, :2] - np.asarray(mesh.centroid)[:2])
    ext = v.max(axis=0) if len(v) else np.zeros(2)
    return bool(ext.max() > 0 and ext.min() >= min_ratio * ext.max())


def clearly_best_turn(costs: list[float], ratio: float) -> int | None:
    """Given a touch's alignment costs from the estimate (first) and from each of its outline turns, the
    index of the turn that fits best when it fits clearly better than the estimate (below ``ratio`` times
    its cost), else None. Turns that tie with each other go to the lowest cost: the estimate is refuted
    either way (a square board's two quarter turns can both fit a symmetric pad field nearly as well).
    An estimate whose alignment failed refutes nothing: a turn's fit is then no evidence."""
    c = np.array([x if x is not None and np.isfinite(x) else np.inf for x in costs], dtype=np.float64)
    if len(c) < 2 or not np.isfinite(c[0]):
        return None
    best = int(np.argmin(c))
    if best == 0 or not c[best] < ratio * c[0]:
        return None
    return best


class TouchTurn:
    """The first touch's say on the turns the outline cannot tell, for an outline with a quarter turn among
    them (a square part; all its turns are then tried). The turns are found from the mesh here, at start-up,
    not at the moment of contact; ``ratio`` 0 turns the check off."""

    def __init__(self, mesh, ratio: float, symmetry=None):
        self.ratio, self.symmetry = float(ratio), symmetry
        self._turns = [T for T in outline_turns(mesh) if not self._symmetric(T)] \
            if self.ratio > 0 and _squarish(mesh) else []
        self.record: dict | None = None          # the costs and the choice, for the diagnostics

    def decide(self, turn_costs: Callable[[list[np.ndarray]], list[float]]) -> np.ndarray | None:
        """The turn (``obj_T_obj'``) to re-seed the estimate on, or None. ``turn_costs(turns)`` gives the
        touch's alignment costs from the estimate and from each turn (``TouchFrontend.turn_costs``)."""
        # a half turn alone is vision's to settle (``TurnCheck``, as the camera closes in): the touch's extra
        # alignments are spent where no edge cost can tell, a quarter turn
        if not any(abs(T[0, 0]) < 0.5 for T in self._turns):
            return None
        costs = turn_costs(self._turns)
        best = clearly_best_turn(costs, self.ratio)
        self.record = {"costs": costs, "turned": best is not None}
        if best is None:
            return None
        turn = self._turns[best - 1]
        self.record["turn_deg"] = float(np.degrees(np.arctan2(turn[1, 0], turn[0, 0])))
        log.warning("the touch fits clearly better with the object turned %.0f deg about its vertical axis "
                    "(cost %.4f against %.4f): re-seeding the estimate turned",
                    self.record["turn_deg"], costs[best], costs[0])
        return turn

    def _symmetric(self, turn: np.ndarray) -> bool:
        """Whether the object's symmetry group (``SymmetryGroup``) holds the turn: then the turned pose is
        the same pose, and aligning from it tells nothing (a can's lid, a square block's top)."""
        g = self.symmetry
        if g is None:
            return False
        if g.continuous_axis == 2:
            return True
        return any(np.allclose(R, turn[:3, :3], atol=1e-6) for R in g.rotations)


def _usable(pose: CamPose) -> bool:
    return bool(pose.converged) and np.isfinite(pose.cost) and pose.cost > 0


def screened(solve_from: SolveFrom, world_T_cam: np.ndarray, range_m: float, gate_m: float, gate_deg: float,
             drop: Callable[[str], object]) -> SolveFrom:
    """``solve_from`` for the turned retries, held to the screen's plausibility and to the pose it started
    from (within the edge gate): a solve that runs off to where no model edge is compared has a tiny cost
    and would look clearly better. A rejected solve comes back not converged (so it neither replaces the
    pose nor votes), and is counted through ``drop`` (the screen's)."""
    def solve_turned(start: np.ndarray) -> CamPose:
        pose = solve_from(start)
        if not pose.converged:
            return pose
        why, kind = implausible(pose, world_T_cam, range_m), "turned solve implausible"
        if not why:
            dt, dr = pose_distance_m_rad(world_T_cam @ pose.cam_T_obj, world_T_cam @ start)
            dr = float(np.degrees(dr))
            if dt > gate_m or dr > gate_deg:
                why, kind = f"moved {1e3 * dt:.0f} mm / {dr:.1f} deg from its start", "turned solve left its start"
        if not why:
            return pose
        log.info("turned edge solve rejected: %s", why)
        drop(kind)
        return dataclasses.replace(pose, converged=False, reason=f"turned solve rejected: {why}")
    return solve_turned


class TurnCheck:
    """Solves from the half-turned pose and sums, view by view, how much better it fits."""

    def __init__(self, mesh, cost_ratio: float, votes: int):
        self.flip = vertical_flip(mesh.centroid)
        self.cost_ratio, self.votes_needed = cost_ratio, max(1, int(votes))
        self.checks: list[dict] = []
        self.evidence = 0.0          # Σ log(turned cost / cost) over the closer-in checks

    def best_turned(self, pose: CamPose, solve_from: SolveFrom) -> tuple[CamPose | None, dict]:
        """The turned solve if it fits clearly better than ``pose`` (else None), and the costs."""
        turned = solve_from(pose.cam_T_obj @ self.flip)
        better = _usable(turned) and turned.cost < self.cost_ratio * pose.cost
        record = {"cost": float(pose.cost), "turned_cost": float(turned.cost), "turned": bool(better)}
        return (turned if better else None), record

    def vote(self, pose: CamPose, solve_from: SolveFrom, **context) -> CamPose | None:
        """One closer-in check; the turned solve once the evidence for the half turn is strong enough.

        Each check adds log(turned cost / cost), clipped to ±``MAX_CHECK_EVIDENCE``. The turn is taken when
        the sum falls below log(``cost_ratio``) after at least ``votes`` checks: a square board's true half
        turn fits each view only 2–3 % better, but does so view after view."""
        turned = solve_from(pose.cam_T_obj @ self.flip) if _usable(pose) else None
        ok = turned is not None and _usable(turned)
        if ok:
            self.evidence += float(np.clip(np.log(turned.cost / pose.cost), -MAX_CHECK_EVIDENCE, MAX_CHECK_EVIDENCE))
        self.checks.append({**context, "cost": float(pose.cost),
                            "turned_cost": float(turned.cost) if turned is not None else float("nan"),
                            "evidence": round(self.evidence, 4)})
        if not ok or len(self.checks) < self.votes_needed or self.evidence >= np.log(self.cost_ratio):
            return None
        log.warning("edge solves keep fitting better turned by pi (evidence %.3f over %d checks): "
                    "re-seeding the object pose turned", self.evidence, len(self.checks))
        return turned
