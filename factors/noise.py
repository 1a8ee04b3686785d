"""Noise-model helpers: validated Gaussians, rank-aware whitening and the Huber wrapper.

GTSAM accepts some inputs without complaint that it then mishandles: ``Diagonal.Sigmas`` with a zero
sigma becomes a hard constraint, and a Gaussian built from a singular non-diagonal matrix is garbage.
These helpers refuse those cases with a ``MeasurementError`` that names the value.
"""

from __future__ import annotations

from typing import Literal

import gtsam
import numpy as np

from vtloc.frontends.core.errors import MeasurementError
from vtloc.frontends.core.measurements import check_matrix
from vtloc.frontends.core.poses import skew

RobustKind = Literal["none", "huber"]


def diagonal_sigmas(sigmas, name: str = "sigmas") -> gtsam.noiseModel.Diagonal:
    """``Diagonal.Sigmas`` that refuses zero, negative or non-finite sigmas (a zero would be a constraint)."""
    s = np.asarray(sigmas, dtype=np.float64).ravel()
    if s.size == 0 or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise MeasurementError(f"{name}: sigmas must be finite and positive, got {s.tolist()}")
    return gtsam.noiseModel.Diagonal.Sigmas(s)


def gaussian_from_covariance(cov, name: str = "covariance") -> gtsam.noiseModel.Base:
    """A Gaussian noise model from a full-rank symmetric covariance (diagonal models where it is diagonal)."""
    cov = np.asarray(cov, dtype=np.float64)
    n = cov.shape[0] if cov.ndim == 2 else 0
    cov = check_matrix(name, cov, (n, n), psd=True, allow_singular=False)
    if np.count_nonzero(cov - np.diag(np.diag(cov))) == 0:
        return diagonal_sigmas(np.sqrt(np.diag(cov)), name)
    eig = np.linalg.eigvalsh(cov)
    if eig.min() <= 1e-15 * eig.max():
        raise MeasurementError(f"{name}: numerically singular (eigenvalues {eig.min():.3g} .. {eig.max():.3g})")
    return gtsam.noiseModel.Gaussian.Covariance(0.5 * (cov + cov.T))


def rank_aware_sqrt_information(
    information, rel_tol: float = 1e-6, max_eigenvalue: float = 1e12, name: str = "information"
) -> tuple[np.ndarray, np.ndarray]:
    """Whitening rows for a possibly rank-deficient information matrix Λ.

    Returns ``(W, unobserved)``: W is r×n with ``WᵀW ≈ Λ`` over the observed directions (eigenvalues above
    ``rel_tol`` × the largest, capped at ``max_eigenvalue`` so no direction claims more than that), and
    ``unobserved`` is n×(n−r), an orthonormal basis of the directions the measurement says nothing about.
    """
    n = np.asarray(information).shape[0] if np.asarray(information).ndim == 2 else 0
    info = check_matrix(name, information, (n, n), psd=True)
    eigval, eigvec = np.linalg.eigh(0.5 * (info + info.T))
    top = float(eigval.max()) if n else 0.0
    if top <= 0:
        raise MeasurementError(f"{name}: observes no direction (all eigenvalues are zero)")
    observed = eigval > rel_tol * top
    lam = np.minimum(eigval[observed], max_eigenvalue)
    W = np.sqrt(lam)[:, None] * eigvec[:, observed].T
    return W, eigvec[:, ~observed]


def robust(model: gtsam.noiseModel.Base, kind: RobustKind, k: float) -> gtsam.noiseModel.Base:
    """Wrap ``model`` in a Huber kernel (threshold ``k`` in whitened units), or return it unchanged."""
    if kind == "none":
        return model
    if kind == "huber":
        if not k > 0:
            raise MeasurementError(f"huber k: must be positive, got {k}")
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(float(k)), model)
    raise MeasurementError(f"robust kernel: {kind!r} is not one of ('none', 'huber')")


def pivot_rotation_covariance(rot_sigma_rad: float, trans_sigma_m: float, pivot_m) -> np.ndarray:
    """6×6 right-tangent covariance of a pose whose error is a rotation about ``pivot_m`` (in its own frame).

    A small rotation ω about pivot p moves the frame's origin by p × ω, so the tangent is [ω, [p]× ω]; the
    isotropic ``trans_sigma_m`` is added on the translation block to keep the matrix full rank.
    """
    if not (rot_sigma_rad > 0 and trans_sigma_m > 0):
        raise MeasurementError(f"play sigmas must be positive, got {rot_sigma_rad}, {trans_sigma_m}")
    J = np.vstack([np.eye(3), skew(np.asarray(pivot_m, dtype=np.float64))])
    cov = rot_sigma_rad**2 * (J @ J.T)
    cov[3:, 3:] += trans_sigma_m**2 * np.eye(3)
    return cov
