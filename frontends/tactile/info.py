"""Honest information from a tactile alignment: rank-aware JᵀJ, its observed subspace and a verdict.

Tangent convention: GTSAM's right perturbation of ``gel_T_obj``, ξ = [ω (rad), v (m)], so
``gel_T_obj · Exp(ξ)`` (to first order R·exp(ω), t + R·v). To compare rotations with translations, the
solvers work in a scaled tangent ξ_s = S·ξ with S = diag(L, L, L, 1000, 1000, 1000): ω times the contact's
lever L (mm) and v in mm, so every scaled unit moves some contact point by about one mm.

A direction is observed only when its eigenvalue is a fair share of the strongest one and its standard
deviation is small in mm and in degrees; every other direction gets exactly zero information, never a
tiny one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from vtloc.frontends.core.poses import skew

REL_EIG_TOL = 1e-7        # eigenvalues below this share of the largest are numerical noise
MAX_OBSERVED_STD_MM = 0.5   # a direction whose translation is known worse than this is not claimed
MAX_OBSERVED_STD_DEG = 1.0  # nor one whose rotation is
QUALITY_BY_RANK = {6: "textured", 5: "ridge", 4: "ridge", 3: "flat"}


def tangent_scale(lever_mm: float) -> np.ndarray:
    """S of ξ_s = S·ξ (see the module docstring)."""
    L = max(float(lever_mm), 1e-3)
    return np.array([L, L, L, 1000.0, 1000.0, 1000.0])


def retract(T: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """T · Exp(ξ) with ξ = [ω, v] (rad, m), rotation by the exponential map, translation R·v."""
    out = np.array(T, dtype=np.float64)
    out[:3, :3] = T[:3, :3] @ Rotation.from_rotvec(xi[:3]).as_matrix()
    out[:3, 3] = T[:3, 3] + T[:3, :3] @ xi[3:]
    return out


def local(T0: np.ndarray, T1: np.ndarray) -> np.ndarray:
    """The ξ with retract(T0, ξ) = T1 (exact inverse of ``retract``)."""
    R0 = T0[:3, :3]
    w = Rotation.from_matrix(R0.T @ T1[:3, :3]).as_rotvec()
    return np.concatenate([w, R0.T @ (T1[:3, 3] - T0[:3, 3])])


@dataclass
class Observability:
    """The eigen-split of a scaled normal matrix H_s = J_sᵀ J_s (whitened residuals)."""

    eigvals: np.ndarray        # ascending
    eigvecs: np.ndarray        # columns, scaled tangent
    observed: np.ndarray       # bool per eigenpair: claimed (numerically there and within the std caps)
    scale: np.ndarray          # S
    present: np.ndarray | None = None   # bool per eigenpair: numerically there (Gauss-Newton may step)

    @property
    def rank(self) -> int:
        return int(self.observed.sum())

    @property
    def observed_basis(self) -> np.ndarray:
        return self.eigvecs[:, self.observed]

    @property
    def unobserved_basis(self) -> np.ndarray:
        return self.eigvecs[:, ~self.observed]

    def information(self) -> np.ndarray:
        """6×6 information in the unscaled tangent [rad, m]; exactly zero along unobserved directions."""
        U = self.observed_basis
        H_s = U @ np.diag(self.eigvals[self.observed]) @ U.T
        S = np.diag(self.scale)
        info = S @ H_s @ S
        return 0.5 * (info + info.T)

    def information_with_systematic(self, sigma_rot_rad: float, trans_cov_m2: np.ndarray,
                                    pivot_m: np.ndarray | None = None) -> np.ndarray:
        """``information()`` with a systematic pose error ξ_sys ~ N(0, blockdiag(σ_r²·I, trans_cov_m2))
        added to what the patch observes: the reconstruction's own bias (calibration, Poisson drift), which
        no number of pixels averages away. ``trans_cov_m2`` (3×3) is in the tangent's translation axes.

        The bias turns the pose about the contact, ``pivot_m`` (object frame, m), not about the object's
        origin: a turn ω there moves the origin by ω × (origin − pivot), so in the tangent (whose v is the
        origin's shift) the error is ξ = P·[ω, u] with P = [[I, 0], [[pivot]×, I]]. Without it, a 2° bias on
        a contact 35 mm from the origin would claim the origin's place 1.2 mm better than it is known.

        The patch measures z = Aᵀξ with A = S·U (observed eigenvectors, unscaled), noise diag(1/λ); the
        systematic term adds Aᵀ C_sys A to that noise. The result A (diag(1/λ) + Aᵀ C_sys A)⁻¹ Aᵀ is still
        exactly zero along every unobserved direction, and never stronger than C_sys⁻¹ allows.
        """
        C_sys = np.zeros((6, 6))
        C_sys[:3, :3] = sigma_rot_rad**2 * np.eye(3)
        C_sys[3:, 3:] = np.asarray(trans_cov_m2, dtype=np.float64).reshape(3, 3)
        if pivot_m is not None:
            P = np.eye(6)
            P[3:, :3] = skew(pivot_m)
            C_sys = P @ C_sys @ P.T
        if not C_sys.any():
            return self.information()
        U = self.observed_basis
        if U.shape[1] == 0:
            return np.zeros((6, 6))
        A = self.scale[:, None] * U
        C_z = np.diag(1.0 / self.eigvals[self.observed]) + A.T @ C_sys @ A
        info = A @ np.linalg.solve(C_z, A.T)
        return 0.5 * (info + info.T)

    def unclaimed_reset(self, delta: np.ndarray, max_sigmas: float) -> np.ndarray:
        """The step toward ``delta`` (tangent, estimate → prior) along the directions not claimed.

        A direction the patch does not see at all goes the whole way back to the prior. One it sees, but
        too weakly to claim, goes back only as far as the patch allows: at most ``max_sigmas`` of its own
        std. A linear reset along a weak eigenvector that mixes a turn with a shift would otherwise turn
        a prior's few-mm shift into a turn of many degrees that the data rule out.
        """
        c = self.eigvecs.T @ (self.scale * delta)
        present = self.present if self.present is not None else self.observed
        std_s = 1.0 / np.sqrt(np.maximum(self.eigvals, 1e-300))
        bound = np.where(present, max_sigmas * std_s, np.inf)
        c = np.where(self.observed, 0.0, np.clip(c, -bound, bound))
        return (self.eigvecs @ c) / self.scale

    def solve(self, H_s: np.ndarray, g_s: np.ndarray, damping: float = 0.0) -> np.ndarray:
        """Gauss-Newton/LM step −(H + μ)⁻¹ g in the unscaled tangent, restricted to the directions that are
        numerically present. Far from the optimum the misfit inflates every std, so the caps would freeze
        the solve; whatever a weak direction gains is put back toward the prior at the end (``unclaimed_reset``)."""
        use = self.present if self.present is not None else self.observed
        U = self.eigvecs[:, use]
        lam = self.eigvals[use]
        step_s = -U @ ((U.T @ g_s) / (lam + damping * lam.max() if lam.size else 1.0))
        return step_s / self.scale


def observability(H_s: np.ndarray, scale: np.ndarray, *, noise_scale: float = 1.0,
                  rel_tol: float = REL_EIG_TOL, max_std_mm: float = MAX_OBSERVED_STD_MM,
                  max_std_deg: float = MAX_OBSERVED_STD_DEG) -> Observability:
    """Split H_s (already whitened, so that H_s⁻¹ is a covariance in the scaled tangent) into observed
    and not. An eigen-direction is observed when it is numerically there and both its rotation part
    (deg) and its translation part (mm) are known better than the caps: on a small contact the lever
    is short, and a scaled mm can hide a large turn. ``noise_scale`` inflates the covariance first.
    """
    H = 0.5 * (np.asarray(H_s, dtype=np.float64) + np.asarray(H_s, dtype=np.float64).T)
    S = np.asarray(scale, dtype=np.float64)
    lam, vec = np.linalg.eigh(H)
    top = max(float(lam[-1]), 1e-300)
    std_s = np.sqrt(noise_scale / np.maximum(lam, 1e-300))
    rot_std_deg = np.degrees(std_s * np.linalg.norm(vec[:3] / S[:3, None], axis=0))
    trans_std_mm = std_s * np.linalg.norm(vec[3:] / S[3:, None], axis=0) * 1000.0
    present = lam > rel_tol * top
    observed = present & (rot_std_deg < max_std_deg) & (trans_std_mm < max_std_mm)
    return Observability(np.maximum(lam, 0.0), vec, observed, S, present)


def quality_for_rank(rank: int) -> str:
    """The verdict for a patch that observes ``rank`` directions (below 3 nothing is trusted)."""
    return QUALITY_BY_RANK.get(rank, "no_contact")
