"""Honest, rank-aware covariance of a pose that a gradient-descent frontend settled on.

The paper's frontends return a pose and no uncertainty. Before such a pose becomes a factor it needs one
that neither overclaims nor hides what the data cannot see. Here it comes from the curvature of the
frontend's own final misfit: the residual vector r(T) that its cost sums, differentiated by central
differences along the six directions of the right tangent ξ = [ω, v] (``T · Exp(ξ)``; rotation by the
exponential map, translation R·v). Its Gauss-Newton curvature H = JᵀJ with the misfit's own scale σ̂²
(the mean squared residual), counted once per ``correlation`` residuals (neighbouring pixels of a
distance transform or a low-passed gel are not independent samples), gives

    C = σ̂² · correlation · H⁻¹  +  δ δᵀ,    δ = −H⁻¹ Jᵀ r,

where δ, the Newton step still left at the final pose, says how far from its own minimum a
budget-bounded descent stopped: a descent cut short is as uncertain as the step it did not take.

Rank-aware: the split is made in a scaled tangent (ω times ``lever_m``) so that rotations and translations
compare. An eigen-direction that is numerically absent, or known worse than ``max_std_m`` / ``max_std_deg``,
is not claimed: its variance is inflated to ``inflate_std_m`` / ``inflate_std_deg``, never left tiny, and
it is reported. With fewer than ``min_rank`` directions claimed there is no measurement (reason given).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vtloc.frontends.core.poses import rotvec_to_matrix


@dataclass(frozen=True)
class CurvatureSettings:
    step_rot_rad: float = np.radians(0.5)   # central-difference probes
    step_trans_m: float = 0.001
    correlation: float = 100.0              # residuals per independent sample
    rel_tol: float = 1e-6                   # eigenvalues below this share of the largest are absent
    max_std_m: float = 0.02                 # a direction known worse than this is not claimed ...
    max_std_deg: float = 10.0               # ... nor one whose rotation is
    inflate_std_m: float = 0.05             # what an unclaimed direction is given instead
    inflate_std_deg: float = 20.0
    min_rank: int = 3


@dataclass
class CurvatureResult:
    cov: np.ndarray | None                 # 6×6, right tangent [ω, v]; None: no measurement (see reason)
    rank: int                              # directions claimed
    sigma: float                           # the misfit's scale σ̂ (residual units)
    newton_step: np.ndarray                # δ, right tangent [rad, m]
    inflated: list[str] = field(default_factory=list)   # the unclaimed directions, described
    reason: str = ""

    def as_dict(self) -> dict:
        return {"rank": self.rank, "sigma": self.sigma,
                "newton_step_mm": float(1e3 * np.linalg.norm(self.newton_step[3:])),
                "newton_step_deg": float(np.degrees(np.linalg.norm(self.newton_step[:3]))),
                "inflated": list(self.inflated), "reason": self.reason}


def retract(T: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """T · Exp(ξ) with ξ = [ω, v] (rad, m), rotation by the exponential map, translation R·v."""
    out = np.array(T, dtype=np.float64)
    out[:3, :3] = T[:3, :3] @ rotvec_to_matrix(xi[:3])
    out[:3, 3] = T[:3, 3] + T[:3, :3] @ xi[3:]
    return out


def residual_jacobian(residual: Callable[[np.ndarray], np.ndarray], T: np.ndarray,
                      settings: CurvatureSettings) -> tuple[np.ndarray, np.ndarray]:
    """(r(T), ∂r/∂ξ by central differences): 13 evaluations of ``residual``."""
    r0 = np.asarray(residual(T), dtype=np.float64).ravel()
    steps = np.array([settings.step_rot_rad] * 3 + [settings.step_trans_m] * 3)
    J = np.empty((r0.size, 6))
    for k in range(6):
        e = np.zeros(6)
        e[k] = steps[k]
        plus = np.asarray(residual(retract(T, e)), dtype=np.float64).ravel()
        minus = np.asarray(residual(retract(T, -e)), dtype=np.float64).ravel()
        if plus.shape != r0.shape or minus.shape != r0.shape:
            raise ValueError(f"residual: its size changed under a probe ({r0.shape} -> {plus.shape}, {minus.shape})")
        J[:, k] = (plus - minus) / (2.0 * steps[k])
    return r0, J


def curvature_covariance(r: np.ndarray, J: np.ndarray, lever_m: float,
                         settings: CurvatureSettings = CurvatureSettings()) -> CurvatureResult:
    """The covariance of the module docstring from a residual vector ``r`` (n) and its Jacobian ``J`` (n×6)."""
    r = np.asarray(r, dtype=np.float64).ravel()
    J = np.asarray(J, dtype=np.float64)
    if J.ndim != 2 or J.shape != (r.size, 6):
        raise ValueError(f"J: expected shape ({r.size}, 6) for {r.size} residuals, got {J.shape}")
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J))):
        return CurvatureResult(None, 0, float("nan"), np.zeros(6), [], "the misfit or its derivative is not finite")
    if not np.isfinite(lever_m) or lever_m <= 0:
        raise ValueError(f"lever_m: must be a positive length, got {lever_m}")
    active = np.any(J != 0.0, axis=1) | (r != 0.0)
    n = int(active.sum())
    if n <= 6:
        return CurvatureResult(None, 0, float("nan"), np.zeros(6), [], f"only {n} residuals respond to the pose")
    sigma2 = float(np.sum(r[active] ** 2) / (n - 6))
    sigma2 = max(sigma2, 1e-12)
    S = np.array([lever_m] * 3 + [1.0] * 3)              # ξ_s = S ξ: rotations as lever-arm metres
    Js = J / S
    H_s = Js.T @ Js
    g_s = Js.T @ r
    lam, U = np.linalg.eigh(0.5 * (H_s + H_s.T))
    top = max(float(lam[-1]), 1e-300)
    scale2 = sigma2 * settings.correlation
    std_s = np.sqrt(scale2 / np.maximum(lam, 1e-300))
    rot_std_deg = np.degrees(std_s * np.linalg.norm(U[:3] / S[:3, None], axis=0))
    trans_std_m = std_s * np.linalg.norm(U[3:] / S[3:, None], axis=0)
    present = lam > settings.rel_tol * top
    claimed = present & (rot_std_deg < settings.max_std_deg) & (trans_std_m < settings.max_std_m)
    # the Newton step left, in the claimed directions only (an absent one has no step to speak of)
    coef = np.where(claimed, -(U.T @ g_s) / np.maximum(lam, 1e-300), 0.0)
    delta_s = U @ coef
    var_s = np.where(claimed, scale2 / np.maximum(lam, 1e-300), 0.0)
    inflated = []
    infl_rot = np.radians(settings.inflate_std_deg) * lever_m
    for k in np.flatnonzero(~claimed):
        u = U[:, k]
        rot_part, trans_part = np.linalg.norm(u[:3]), np.linalg.norm(u[3:])
        # an unclaimed direction gets the inflated std of what it mostly moves (rotation or translation)
        var_s[k] = (infl_rot if rot_part >= trans_part else settings.inflate_std_m) ** 2
        why = "absent" if not present[k] else f"{rot_std_deg[k]:.1f} deg / {1e3 * trans_std_m[k]:.1f} mm"
        inflated.append(f"{'rotation' if rot_part >= trans_part else 'translation'}-like direction ({why})")
    rank = int(claimed.sum())
    delta = delta_s / S
    if rank < settings.min_rank:
        return CurvatureResult(None, rank, float(np.sqrt(sigma2)), delta, inflated,
                               f"only {rank} of 6 directions are observed well enough (need {settings.min_rank})")
    cov_s = (U * var_s) @ U.T + np.outer(delta_s, delta_s)
    cov = cov_s / np.outer(S, S)
    return CurvatureResult(0.5 * (cov + cov.T), rank, float(np.sqrt(sigma2)), delta, inflated)
