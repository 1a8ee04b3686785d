"""The estimator's iSAM2 upkeep (DESIGN §6.1, §6.4): pushing pending factors, relinearizing at a touch,
rebuilding, and folding old keyframes into a fixed-lag marginal.

``SolverUpkeep`` is a part of ``Estimator`` (which inherits it) kept in its own module, like
``TouchGating``: it works on the estimator's live solver (``_isam``), its factor slots (``_live``,
``_pending``) and its keyframe track.
"""

from __future__ import annotations

import gtsam
import numpy as np

from vtloc.fusion.estimator.fixed_lag import marginalize


class SolverUpkeep:
    """iSAM2 maintenance for ``Estimator``; not used on its own."""

    def _push(self) -> None:
        """Send pending factors and values to iSAM2 and run one update."""
        graph = gtsam.NonlinearFactorGraph()
        slots = [s for s in self._pending if s in self._live]
        for s in slots:
            graph.add(self._live[s])
        self._isam.update(graph, self._pending_values)
        self._pending = []
        self._pending_values = gtsam.Values()

    def _isam_pose(self, key: int) -> gtsam.Pose3 | None:
        return self._isam.calculateEstimatePose3(key) if self._isam.valueExists(key) else None

    def _isam_marginal(self, key: int) -> np.ndarray:
        return self._isam.marginalCovariance(key)

    def _relinearize_all(self) -> None:
        """Rebuild iSAM2 linearized at the current estimate, then settle it.

        Play corrections (a few mrad) stay below the relinearization threshold, so without this the hand
        poses keep their FK linearization point. A touch is rare and is the moment the estimate must be as
        exact as a batch solve, so the O(N) rebuild is paid then (and on request), not per keyframe.
        """
        self._rebuild(self._isam.calculateEstimate())

    def _rebuild(self, values: gtsam.Values) -> None:
        graph = gtsam.NonlinearFactorGraph()
        for factor in self._live.values():
            graph.add(factor)
        self._isam = gtsam.ISAM2(self._isam_params)
        self._isam.update(graph, values)
        for _ in range(self.config.gate_extra_updates):
            self._isam.update()

    def _marginalize_old_keyframes(self) -> None:
        """Past ``max_live_keyframes``, fold the oldest ``marginalize_chunk`` into a marginal (fixed lag).

        iSAM2 is rebuilt on the rest (an amortized-constant cost that also relinearizes everything);
        ``batch()`` still solves every original factor.
        """
        c, track = self.config, self._track
        if c.max_live_keyframes == 0 or track.live_count <= c.max_live_keyframes:
            return
        new_first = track.first_live + min(c.marginalize_chunk, track.live_count - 1)
        old = [kf.key for kf in track.keyframes[track.first_live:new_first]]
        self._live, kept, self._next_slot = marginalize(self._live, self._isam.calculateEstimate(), old,
                                                        self._next_slot)
        track.first_live = new_first
        self._rebuild(kept)
        self._counts["marginalized_keyframes"] += len(old)

    @staticmethod
    def _total_cost(isam: gtsam.ISAM2) -> float:
        return float(isam.getFactorsUnsafe().error(isam.calculateEstimate()))
