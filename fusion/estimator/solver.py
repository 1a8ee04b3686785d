"""The estimator's solver: its factors by slot, and the iSAM2 instance that holds the live ones.

Every factor gets a slot when it is added. ``factors`` keeps every one (the batch solve uses them all);
``live`` is what iSAM2 holds: the factors of live keyframes, plus the linear marginals of marginalized ones
(fixed lag). New factors and values wait in ``pending`` until the next ``push``. A touch is tried on deep
copies of the solver (``trial``); the chosen trial is ``adopt``-ed, so a rejected touch leaves no factor.
"""

from __future__ import annotations

from collections.abc import Callable

import gtsam
import numpy as np

from vtloc.factors.pose3 import to_pose3
from vtloc.fusion.estimator.config import EstimatorConfig
from vtloc.fusion.estimator.fixed_lag import marginalize
from vtloc.fusion.estimator.keyframes import KeyframeTrack


class Solver:
    def __init__(self, config: EstimatorConfig):
        self.config = config
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(config.relinearize_threshold)
        params.relinearizeSkip = config.relinearize_skip
        self.params = params
        self.isam = gtsam.ISAM2(params)
        self.factors: dict[int, gtsam.NonlinearFactor] = {}   # every factor (rejected touches never enter)
        self.live: dict[int, gtsam.NonlinearFactor] = {}      # what iSAM2 holds
        self.pending: list[int] = []                          # slots not yet sent to iSAM2
        self.pending_values = gtsam.Values()
        self.initial = gtsam.Values()                         # first guesses, the batch solve's start
        self.next_slot = 0
        # called with the estimate while converging; True when it re-weighted factors (then keep going)
        self.reweight: Callable[[gtsam.Values], bool] | None = None

    # ------------------------------------------------------------------------------------ contents
    def add(self, factor: gtsam.NonlinearFactor) -> int:
        """A new factor, sent to iSAM2 at the next ``push``; returns its slot."""
        slot = self.next_slot
        self.next_slot += 1
        self.factors[slot] = factor
        self.live[slot] = factor
        self.pending.append(slot)
        return slot

    def insert(self, key: int, pose: np.ndarray) -> None:
        """A new variable with its first guess (a 4×4 pose)."""
        p = to_pose3(pose)
        self.pending_values.insert(key, p)
        self.initial.insert(key, p)

    def insert_vector(self, key: int, value: np.ndarray) -> None:
        """A new vector variable (a camera's latency) with its first guess."""
        v = np.asarray(value, dtype=np.float64)
        self.pending_values.insert(key, v)
        self.initial.insert(key, v)

    # ------------------------------------------------------------------------------------- solving
    def push(self) -> None:
        """Send pending factors and values to iSAM2 and run one update."""
        graph = gtsam.NonlinearFactorGraph()
        for s in [s for s in self.pending if s in self.live]:
            graph.add(self.live[s])
        self.isam.update(graph, self.pending_values)
        self.pending = []
        self.pending_values = gtsam.Values()

    def pose(self, key: int) -> gtsam.Pose3 | None:
        return self.isam.calculateEstimatePose3(key) if self.isam.valueExists(key) else None

    def vector(self, key: int) -> np.ndarray | None:
        return np.asarray(self.isam.calculateEstimateVector(key)) if self.isam.valueExists(key) else None

    def marginal(self, key: int) -> np.ndarray:
        return self.isam.marginalCovariance(key)

    def values(self) -> gtsam.Values:
        return self.isam.calculateEstimate()

    def relinearize_all(self) -> None:
        """Rebuild iSAM2 linearized at the current estimate, then settle it.

        Play corrections (a few mrad) stay below the relinearization threshold, so without this the hand
        poses keep their FK linearization point. A touch is rare and is the moment the estimate must be as
        exact as a batch solve, so the O(N) rebuild is paid then (and on request), not per keyframe.
        """
        self._rebuild(self.isam.calculateEstimate())

    def converge(self, max_rebuilds: int = 8, rel_tol: float = 1e-7) -> None:
        """Relinearize until the total cost stops falling (relative change below ``rel_tol``).

        With the calibration as variables the graph has weak, coupled directions (a camera's latency, its
        extrinsic along the motion and the object's depth), where one rebuild leaves the estimate several
        mm short of the optimum; the touch gate and the final estimate need the optimum."""
        self.relinearize_all()
        cost = self.total_cost(self.isam)
        for _ in range(max_rebuilds - 1):
            reweighted = self.reweight is not None and self.reweight(self.isam.calculateEstimate())
            self.relinearize_all()
            new = self.total_cost(self.isam)
            if not reweighted and cost - new <= rel_tol * max(abs(cost), 1e-12):
                return
            cost = new

    def _rebuild(self, values: gtsam.Values) -> None:
        graph = gtsam.NonlinearFactorGraph()
        for factor in self.live.values():
            graph.add(factor)
        self.isam = gtsam.ISAM2(self.params)
        self.isam.update(graph, values)
        for _ in range(self.config.gate_extra_updates):
            self.isam.update()

    def marginalize_old_keyframes(self, track: KeyframeTrack) -> int:
        """Past ``max_live_keyframes``, fold the oldest ``marginalize_chunk`` into a marginal (fixed lag).

        iSAM2 is rebuilt on the rest (an amortized-constant cost that also relinearizes everything); the
        batch solve still uses every original factor. Returns how many keyframes were folded.
        """
        c = self.config
        if c.max_live_keyframes == 0 or track.live_count <= c.max_live_keyframes:
            return 0
        new_first = track.first_live + min(c.marginalize_chunk, track.live_count - 1)
        old = [kf.key for kf in track.keyframes[track.first_live:new_first]]
        self.live, kept, self.next_slot = marginalize(self.live, self.isam.calculateEstimate(), old, self.next_slot)
        track.first_live = new_first
        self._rebuild(kept)
        return len(old)

    # ---------------------------------------------------------------------------------- touch trials
    def trial(self, factor: gtsam.NonlinearFactor) -> gtsam.ISAM2:
        """A deep copy of iSAM2 with ``factor`` added and settled; the live solver is untouched."""
        trial = gtsam.ISAM2(self.isam)
        graph = gtsam.NonlinearFactorGraph()
        graph.add(factor)
        trial.update(graph, gtsam.Values())
        for _ in range(self.config.gate_extra_updates):
            trial.update()
        return trial

    def adopt(self, trial: gtsam.ISAM2, factor: gtsam.NonlinearFactor) -> None:
        """A trial becomes the live solver; it already holds ``factor``, which gets a slot."""
        self.isam = trial
        self.factors[self.next_slot] = factor
        self.live[self.next_slot] = factor
        self.next_slot += 1

    @staticmethod
    def total_cost(isam: gtsam.ISAM2) -> float:
        return float(isam.getFactorsUnsafe().error(isam.calculateEstimate()))
