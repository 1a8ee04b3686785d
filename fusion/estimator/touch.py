"""The estimator's touches (DESIGN §6.3): χ² gating of tactile factors with candidate selection, and the
paper's sequential replacement.

``TouchGating`` is a part of ``Estimator`` (which inherits it) kept in its own module: it reads and
replaces the estimator's live iSAM2 solver and factor slots, and uses its placement and bookkeeping.

Fused mode: the solver is first converged and relinearized, so the cost before the touch is a minimum.
Each candidate pose is then tried on a deep copy of the solver; its χ² is twice the cost increase. The
best passing candidate's copy becomes the live solver, so a rejected touch leaves no factor behind.
"""

from __future__ import annotations

import gtsam
import numpy as np

from vtloc.factors.tactile import TactileWhitening, tactile_factor, tactile_whitening
from vtloc.frontends.core.measurements import Tactile, check_matrix
from vtloc.frontends.core.poses import adjoint, check_matrix4, inverse
from vtloc.fusion.estimator.gating import GateDecision, gate_candidates
from vtloc.fusion.estimator.keyframes import OBJ_KEY, Keyframe


class TouchGating:
    """Touch handling for ``Estimator``; not used on its own."""

    def _tactile(self, meas: Tactile, prior_cov: np.ndarray | None = None) -> GateDecision:
        stamp = int(meas.stamp_ns)
        if self.mode == "vision":
            self._counts["tactile_ignored"] += 1
            return GateDecision(stamp, False, "vision mode ignores touch")
        if not meas.valid:
            self._skip("tactile", stamp, f"no contact: {meas.reason or 'no reason given'}")
            return GateDecision(stamp, False, f"no contact: {meas.reason or 'no reason given'}")
        try:
            if prior_cov is not None:
                prior_cov = check_matrix("sequential prior covariance", prior_cov, (6, 6), psd=True)
            poses = [c.gel_T_obj for c in meas.candidates] or [meas.gel_T_obj]
            poses = [check_matrix4(p, f"Tactile candidate {i}") for i, p in enumerate(poses)]
            costs = [c.cost for c in meas.candidates] or [meas.residual]
            info = check_matrix("Tactile.information", meas.information, (6, 6), psd=True)
            whitening = tactile_whitening(info, self.config.tactile_rel_eig_tol, self.config.tactile_max_information)
        except ValueError as exc:
            self._skip("tactile", stamp, str(exc))
            return GateDecision(stamp, False, f"invalid: {exc}")
        place = self._place(stamp)
        if isinstance(place, str):
            self._skip("tactile", stamp, place)
            return GateDecision(stamp, False, place)
        hand_T_gel = place.hand_kf_T_hand @ self._hand_T_gel
        if self.mode == "sequential":
            return self._sequential_touch(stamp, place.keyframe, hand_T_gel, poses, costs, whitening, prior_cov)
        if not self._obj_initialized:
            self._init_object(place.keyframe.world_T_hand_fk @ hand_T_gel @ poses[0], None)

        def make(i: int):
            return tactile_factor(place.keyframe.key, OBJ_KEY, hand_T_gel, poses[i], whitening,
                                  self.config.tactile_robust, self.config.tactile_huber_k)

        # converge first (relinearized at the current estimate), so "before" is a minimum and χ² ≥ 0
        self._push()
        self._relinearize_all()
        cost_before = self._total_cost(self._isam)

        trials: dict[int, tuple[gtsam.ISAM2, gtsam.NonlinearFactor]] = {}

        def chi2_of(i: int) -> float:
            trial = gtsam.ISAM2(self._isam)   # a deep copy: trials never touch the live solver
            factor = make(i)
            graph = gtsam.NonlinearFactorGraph()
            graph.add(factor)
            trial.update(graph, gtsam.Values())
            for _ in range(self.config.gate_extra_updates):
                trial.update()
            trials[i] = (trial, factor)
            return 2.0 * (self._total_cost(trial) - cost_before)

        decision = gate_candidates(stamp, whitening.rank, costs, chi2_of, self.config.gate_probability)
        if decision.accepted:
            # the kept candidate's trial was linearized at the converged estimate and already holds the
            # factor: it becomes the live solver; rejected trials are dropped, so their factors are removed
            self._isam, factor = trials[decision.chosen]
            self._factors[self._next_slot] = factor
            self._live[self._next_slot] = factor
            self._next_slot += 1
            self._counts["tactile_accepted"] += 1
        else:
            self._counts["tactile_rejected"] += 1
        return decision

    def _sequential_touch(self, stamp: int, kf: Keyframe, hand_T_gel: np.ndarray, poses: list[np.ndarray],
                          costs: list[float], whitening: TactileWhitening,
                          prior_cov: np.ndarray | None) -> GateDecision:
        """The paper's pipeline: the touch alone replaces the visual estimate (no gating, frontend's best).
        Where the touch does not observe, the covariance is the prior's: ``prior_cov`` (that of the visual
        estimate the touch started from), else this estimator's own vision estimate's."""
        best = int(np.argmin(costs))
        hand_T_obj = hand_T_gel @ poses[best]
        world_T_obj = kf.world_T_hand_fk @ hand_T_obj
        # covariance: FK play moved to O, the touch where it observes, the vision estimate where it does not
        Ad = adjoint(inverse(hand_T_obj))
        play_cov = np.asarray(self._prior_noise.covariance())
        cov = Ad @ play_cov @ Ad.T + np.linalg.pinv(whitening.information, rcond=1e-12, hermitian=True)
        if whitening.unobserved.size:
            vision_cov = self.update().cov if prior_cov is None else prior_cov
            U = whitening.unobserved
            cov = cov + U @ (U.T @ vision_cov @ U) @ U.T
        self._sequential = (world_T_obj, 0.5 * (cov + cov.T), kf)
        self._counts["tactile_accepted"] += 1
        return GateDecision(stamp, True, f"sequential: touch candidate {best} replaces vision", whitening.rank,
                            chosen=best)
