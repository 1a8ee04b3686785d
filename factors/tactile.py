"""Tactile factor: ``world_T_obj = X_contact · hand_T_gel · gel_T_obj_meas``.

The frontend's information matrix Λ (right tangent of ``gel_T_obj``, [ω, v]) is often rank-deficient: a
flat patch observes only distance and two tilts. The factor whitens only the observed directions,
r = W · Log(Z⁻¹ · X⁻¹ · O) with WᵀW ≈ Λ (eigenvalues capped), so it has as many rows as Λ has rank and
exerts no pull at all along the unobserved directions. No noise model is ever built from the singular Λ.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from vtloc.factors.camera_pose import between_error
from vtloc.factors.custom import guarded_custom_factor
from vtloc.factors.noise import RobustKind, rank_aware_sqrt_information, robust
from vtloc.factors.pose3 import to_pose3


@dataclass
class TactileWhitening:
    """Rank-aware whitening of one touch: W is rank×6, ``unobserved`` 6×(6−rank) (hand_T_obj right tangent)."""

    W: np.ndarray
    unobserved: np.ndarray

    @property
    def rank(self) -> int:
        return int(self.W.shape[0])

    @property
    def information(self) -> np.ndarray:
        """WᵀW, the information the factor actually applies."""
        return self.W.T @ self.W


def tactile_whitening(information: np.ndarray, rel_tol: float = 1e-6, max_eigenvalue: float = 1e12) -> TactileWhitening:
    W, unobserved = rank_aware_sqrt_information(information, rel_tol, max_eigenvalue, "Tactile.information")
    return TactileWhitening(W, unobserved)


def tactile_factor(
    hand_key: int,
    obj_key: int,
    hand_T_gel: np.ndarray,
    gel_T_obj_meas: np.ndarray,
    whitening: TactileWhitening,
    robust_kind: RobustKind = "none",
    huber_k: float = 1.345,
) -> gtsam.CustomFactor:
    """Custom factor on (X_contact, O) with the rank-aware whitened between residual.

    ``hand_T_gel`` composed on the left leaves the right tangent of ``gel_T_obj`` unchanged, so Λ applies
    to the ``hand_T_obj`` residual directly.
    """
    Z = to_pose3(np.asarray(hand_T_gel, dtype=np.float64) @ np.asarray(gel_T_obj_meas, dtype=np.float64))
    W = whitening.W
    noise = robust(gtsam.noiseModel.Unit.Create(whitening.rank), robust_kind, huber_k)

    def error_fn(poses, want_jacobians):
        e, H = between_error(poses[0], poses[1], Z, want_jacobians)
        return W @ e, None if H is None else [W @ H[0], W @ H[1]]

    return guarded_custom_factor("tactile", noise, [hand_key, obj_key], error_fn)
