"""χ² gating of tactile factors and candidate selection.

A touch is tried against the current graph: χ² ≈ 2 × (total cost after adding its factor − cost before).
It is accepted when χ² is below the χ² quantile for its rank (22.46 for 6 DoF at 0.999). With several
candidates (repetitive texture), the one that passes with the lowest cost is kept. Every decision is
recorded, including the rejected trials, so the estimate's diagnostics can say why a touch was ignored.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

from scipy.special import chdtri  # scipy.special, not scipy.stats: a tenth of the import time

log = logging.getLogger(__name__)


def chi2_threshold(rank: int, probability: float) -> float:
    """The χ² quantile for ``rank`` degrees of freedom (22.46 for rank 6 at 0.999)."""
    return float(chdtri(rank, 1.0 - probability))


@dataclass
class CandidateTrial:
    index: int               # position in the touch's candidate list
    frontend_cost: float     # the alignment cost the frontend reported
    chi2: float              # 2 × (cost after − cost before)
    passed: bool


@dataclass
class GateDecision:
    """What the estimator did with one touch."""

    stamp_ns: int
    accepted: bool
    reason: str
    rank: int = 0
    threshold: float = float("nan")
    chosen: int | None = None            # index of the kept candidate
    trials: list[CandidateTrial] = field(default_factory=list)

    @property
    def chi2(self) -> float:
        """χ² of the kept candidate, or the lowest one tried when all were rejected."""
        if self.chosen is not None:
            return next((t.chi2 for t in self.trials if t.index == self.chosen), float("nan"))
        return min((t.chi2 for t in self.trials), default=float("nan"))

    def as_dict(self) -> dict:
        return {
            "stamp_ns": self.stamp_ns,
            "accepted": self.accepted,
            "reason": self.reason,
            "rank": self.rank,
            "threshold": self.threshold,
            "chosen": self.chosen,
            "chi2": self.chi2,
            "trials": [t.__dict__.copy() for t in self.trials],
        }


def gate_candidates(
    stamp_ns: int,
    rank: int,
    frontend_costs: list[float],
    chi2_of: Callable[[int], float],
    probability: float,
) -> GateDecision:
    """Try every candidate with ``chi2_of(index)`` and keep the passing one with the lowest χ²."""
    threshold = chi2_threshold(rank, probability)
    trials = []
    for i, cost in enumerate(frontend_costs):
        value = float(chi2_of(i))
        trials.append(CandidateTrial(i, float(cost), value, bool(value <= threshold)))
    passing = [t for t in trials if t.passed]
    if not passing:
        best = min(t.chi2 for t in trials)
        reason = f"rejected: chi2 {best:.2f} above the {probability:g} quantile {threshold:.2f} for rank {rank}"
        log.info("touch at %d %s", stamp_ns, reason)
        return GateDecision(stamp_ns, False, reason, rank, threshold, None, trials)
    best = min(passing, key=lambda t: t.chi2)
    reason = f"accepted candidate {best.index}: chi2 {best.chi2:.2f} <= {threshold:.2f} (rank {rank})"
    return GateDecision(stamp_ns, True, reason, rank, threshold, best.index, trials)
