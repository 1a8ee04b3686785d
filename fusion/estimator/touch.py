"""The estimator's touches: χ² gating of tactile factors with candidate selection (fused mode), and the
paper's sequential replacement (sequential mode).

``TouchGate``: the solver is first converged and relinearized, so the cost before the touch is a minimum.
Each candidate pose is then tried on a deep copy of the solver; its χ² is twice the cost increase. The
best passing candidate's copy becomes the live solver, so a rejected touch leaves no factor behind.

``SequentialTouch``: the touch alone replaces the visual estimate (no gating, the frontend's best
candidate); where the touch does not observe, the covariance is that of the visual estimate it started
from.
"""

from __future__ import annotations

from collections.abc import Callable

import gtsam
import numpy as np

from vtloc.factors.tactile import TactileWhitening
from vtloc.frontends.core.poses import adjoint, inverse
from vtloc.fusion.estimator.config import EstimatorConfig
from vtloc.fusion.estimator.gating import GateDecision, gate_candidates
from vtloc.fusion.estimator.keyframes import Keyframe
from vtloc.fusion.estimator.solver import Solver


class TouchGate:
    """Fused mode: a touch's candidates tried against the graph; the best passing one is kept."""

    def __init__(self, solver: Solver, config: EstimatorConfig):
        self.solver = solver
        self.config = config

    def gate(self, stamp_ns: int, rank: int, costs: list[float],
             make: Callable[[int], gtsam.NonlinearFactor], dry_run: bool = False) -> GateDecision:
        """Gate a touch's candidates (their frontend ``costs``; ``make(i)`` builds candidate i's factor).
        ``dry_run``: decide, but keep nothing (a what-if for benchmarks)."""
        c, solver = self.config, self.solver

        # converge first (relinearized at the current estimate), so "before" is a minimum and χ² ≥ 0
        solver.push()
        solver.converge()
        cost_before = solver.total_cost(solver.isam)
        trials: dict[int, tuple[gtsam.ISAM2, gtsam.NonlinearFactor]] = {}

        def chi2_of(i: int) -> float:
            factor = make(i)
            trial = solver.trial(factor)
            trials[i] = (trial, factor)
            return 2.0 * (solver.total_cost(trial) - cost_before)

        decision = gate_candidates(stamp_ns, rank, costs, chi2_of, c.gate_probability)
        if decision.accepted and not dry_run:
            # the kept candidate's trial was linearized at the converged estimate and already holds the
            # factor: it becomes the live solver; rejected trials are dropped, so their factors are removed
            solver.adopt(*trials[decision.chosen])
        return decision


class SequentialTouch:
    """Sequential mode: the latest touch's estimate, which replaces vision (``result``: None before)."""

    def __init__(self, play_cov: np.ndarray):
        self.play_cov = np.asarray(play_cov, dtype=np.float64)   # FK play, right tangent of world_T_hand
        self.result: tuple[np.ndarray, np.ndarray, Keyframe] | None = None   # world_T_obj, cov, keyframe

    def replace(self, stamp_ns: int, keyframe: Keyframe, hand_T_gel: np.ndarray, poses: list[np.ndarray],
                costs: list[float], whitening: TactileWhitening,
                prior_cov: Callable[[], np.ndarray]) -> GateDecision:
        """The frontend's best candidate replaces the visual estimate. ``prior_cov`` gives the covariance of
        the visual estimate the touch started from, kept where the touch does not observe."""
        best = int(np.argmin(costs))
        hand_T_obj = hand_T_gel @ poses[best]
        world_T_obj = keyframe.world_T_hand_fk @ hand_T_obj
        # covariance: FK play moved to O, the touch where it observes, the vision estimate where it does not
        Ad = adjoint(inverse(hand_T_obj))
        cov = Ad @ self.play_cov @ Ad.T + np.linalg.pinv(whitening.information, rcond=1e-12, hermitian=True)
        if whitening.unobserved.size:
            U = whitening.unobserved
            cov = cov + U @ (U.T @ prior_cov() @ U) @ U.T
        self.result = (world_T_obj, 0.5 * (cov + cov.T), keyframe)
        return GateDecision(stamp_ns, True, f"sequential: touch candidate {best} replaces vision", whitening.rank,
                            chosen=best)
