"""Turn ambiguity of edge poses about the object's vertical axis (DESIGN §5.3).

An outline can fit almost as well turned: a long, nearly symmetric one (the box cutter), or a square
one (the circuit board), turned by π. Agreeing edge solves can all pick the wrong turn,
and the estimate then stays on it, so the pipeline also solves from the turned poses on the same image:
- at first trust, a turn that fits clearly better (``cost_ratio``) replaces the agreed pose;
- closer in, where the outline's details show, the evidence is summed over views, and the estimate is
  re-seeded turned (``Pipeline._reseed``) once it passes the same ratio (``TurnCheck.vote``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vtloc.frontends.measurements import CamPose

log = logging.getLogger(__name__)

MAX_CHECK_EVIDENCE = 0.05   # one check counts as a fit at most 5 % better or worse (a bad solve of the
                            # pose itself would otherwise decide alone)


def vertical_flip(centroid_obj: np.ndarray) -> np.ndarray:
    """``obj_T_obj'``: a half turn about the vertical (obj z) axis through the centroid."""
    c = np.array([centroid_obj[0], centroid_obj[1], 0.0])
    F = np.diag([-1.0, -1.0, 1.0, 1.0])
    F[:3, 3] = c - F[:3, :3] @ c
    return F


def candidate_turns(mesh) -> list[tuple[float, np.ndarray]]:
    """(degrees, obj_T_obj') of the turns an outline may be confused with: the half turn.

    Quarter turns of square outlines (the circuit board) were tried and dropped: on that board's views
    the edge costs preferred a wrong quarter turn as often as the right one."""
    return [(180.0, vertical_flip(mesh.centroid))]


@dataclass
class TurnedSolve:
    turn_deg: float
    obj_T_turned: np.ndarray
    pose: CamPose


class TurnCheck:
    """Solves from every candidate turn of a pose and sums, view by view, how much better each fits."""

    def __init__(self, mesh, cost_ratio: float, votes: int):
        self.turns = candidate_turns(mesh)
        self.cost_ratio, self.votes_needed = cost_ratio, max(1, int(votes))
        self.checks: list[dict] = []
        self._evidence: dict[float, float] = {}     # turn (deg) -> Σ log(turned cost / cost) over checks
        self._checks = 0

    def _solve_turns(self, pose: CamPose, solve_from) -> dict[float, TurnedSolve]:
        out = {}
        for deg, F in self.turns:
            turned = solve_from(pose.cam_T_obj @ F)
            if turned.converged and np.isfinite(turned.cost) and turned.cost > 0:
                out[deg] = TurnedSolve(deg, F, turned)
        return out

    def best_turned(self, pose: CamPose, solve_from: Callable[[np.ndarray], CamPose]) -> tuple[TurnedSolve | None, dict]:
        """The turn whose solve fits clearly better than ``pose`` (None if none does), and the costs."""
        solved = self._solve_turns(pose, solve_from)
        best = min(solved.values(), key=lambda t: t.pose.cost, default=None)
        better = best is not None and best.pose.cost < self.cost_ratio * pose.cost
        record = {"cost": float(pose.cost), "turned_costs": {f"{d:+.0f}": float(t.pose.cost) for d, t in solved.items()},
                  "turned": bool(better), "turn_deg": best.turn_deg if better else 0.0}
        return (best if better else None), record

    def vote(self, pose: CamPose, solve_from, **context) -> TurnedSolve | None:
        """One closer-in check; the turned solve once the evidence for one turn is strong enough.

        Each check adds log(turned cost / cost) per turn, clipped to ±``MAX_CHECK_EVIDENCE``. A turn is
        taken when its sum falls below log(``cost_ratio``) after at least ``votes`` checks and no other
        turn's is lower: a square board's true half turn fits each view only 2–3 % better, but does so
        view after view."""
        solved = self._solve_turns(pose, solve_from) if np.isfinite(pose.cost) and pose.cost > 0 else {}
        for deg, t in solved.items():
            step = float(np.clip(np.log(t.pose.cost / pose.cost), -MAX_CHECK_EVIDENCE, MAX_CHECK_EVIDENCE))
            self._evidence[deg] = self._evidence.get(deg, 0.0) + step
        self._checks += 1
        self.checks.append({**context, "cost": float(pose.cost),
                            "turned_costs": {f"{d:+.0f}": float(t.pose.cost) for d, t in solved.items()},
                            "evidence": {f"{d:+.0f}": round(v, 4) for d, v in self._evidence.items()}})
        if self._checks < self.votes_needed or not self._evidence:
            return None
        deg = min(self._evidence, key=self._evidence.get)
        if self._evidence[deg] >= np.log(self.cost_ratio) or deg not in solved:
            return None
        log.warning("edge solves keep fitting better turned by %.0f deg (evidence %.3f over %d checks): "
                    "re-seeding the object pose turned", deg, self._evidence[deg], self._checks)
        return solved[deg]
