"""Height from a gradient field by Poisson integration.

Solves ∇²z = ∂gx/∂x + ∂gy/∂y on the pixel grid with the 5-point Laplacian, in closed form through the
fast sine or cosine transform:

- ``"dst"``: DST-I with a Dirichlet zero border. The window is padded first, so that the zero border lies
  off the image, where a tactile height map is flat. The DST-I eigenvalue of index k = 0..N−1 is
  2·cos(π(k+1)/(N+1)) − 2.
- ``"dct"``: DCT-II with a Neumann border. Its eigenvalue of index k = 0..N−1 is 2·cos(πk/N) − 2; the
  DC term (k = 0 in both axes) is undetermined and set to 0, and the result is shifted so that its
  border median is 0.

Two widely copied public solvers use the wrong eigenvalue index (k instead of k+1, or N instead of N+1)
and get the depth scale wrong by 24–38 %; the eigenvalues here are the exact ones for the stencil.
The divergence is taken from half-pixel fluxes (central differences inside), which pairs with the 5-point
Laplacian when the gradients are sampled at pixel centres.
"""

from __future__ import annotations

import numpy as np
from scipy import fft

from vtloc.frontends.core.errors import InputError

METHODS = ("dst", "dct")


def divergence(gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """Divergence from half-pixel fluxes (the mean of neighbouring samples), zero flux across the border.

    Inside, this is the central difference; at the border it is the flux form that matches the Neumann
    stencil, so that the DCT solve is consistent there too.
    """
    fx = np.zeros((gx.shape[0], gx.shape[1] + 1))
    fx[:, 1:-1] = 0.5 * (gx[:, 1:] + gx[:, :-1])
    fy = np.zeros((gy.shape[0] + 1, gy.shape[1]))
    fy[1:-1, :] = 0.5 * (gy[1:, :] + gy[:-1, :])
    return (fx[:, 1:] - fx[:, :-1]) + (fy[1:, :] - fy[:-1, :])


def _check(gx, gy) -> tuple[np.ndarray, np.ndarray]:
    gx = np.asarray(gx, dtype=np.float64)
    gy = np.asarray(gy, dtype=np.float64)
    if gx.ndim != 2 or gx.shape != gy.shape or min(gx.shape) < 3:
        raise InputError(f"poisson: gx and gy must be equal 2-D arrays of at least 3x3, got {gx.shape}, {gy.shape}")
    if not (np.all(np.isfinite(gx)) and np.all(np.isfinite(gy))):
        raise InputError("poisson: gradients contain non-finite values")
    return gx, gy


def _dst_solve(rhs: np.ndarray) -> np.ndarray:
    h, w = rhs.shape
    ky = 2.0 * np.cos(np.pi * np.arange(1, h + 1) / (h + 1)) - 2.0
    kx = 2.0 * np.cos(np.pi * np.arange(1, w + 1) / (w + 1)) - 2.0
    spec = fft.dstn(rhs, type=1, norm="ortho")
    spec /= ky[:, None] + kx[None, :]
    return fft.idstn(spec, type=1, norm="ortho")


def _dct_solve(rhs: np.ndarray) -> np.ndarray:
    h, w = rhs.shape
    ky = 2.0 * np.cos(np.pi * np.arange(h) / h) - 2.0
    kx = 2.0 * np.cos(np.pi * np.arange(w) / w) - 2.0
    spec = fft.dctn(rhs, type=2, norm="ortho")
    denom = ky[:, None] + kx[None, :]
    denom[0, 0] = 1.0
    spec /= denom
    spec[0, 0] = 0.0  # the mean height is not observable from gradients
    return fft.idctn(spec, type=2, norm="ortho")


def integrate(gx, gy, method: str = "dst", pad: int | None = None, spacing: float = 1.0) -> np.ndarray:
    """Height map whose gradient is (gx, gy): gx = ∂z/∂u (along columns), gy = ∂z/∂v (along rows).

    Gradients are dimensionless (height units per length unit); the height comes out in the units of
    ``spacing`` (the pixel pitch: 1.0 gives pixels, pixmm gives mm). ``pad`` is the DST window's margin in
    pixels on every side (default: a quarter of the larger image side); it is ignored by ``"dct"``.
    """
    gx, gy = _check(gx, gy)
    if method not in METHODS:
        raise InputError(f"poisson: unknown method {method!r}; use one of {METHODS}")
    if not spacing > 0:
        raise InputError(f"poisson: spacing must be positive, got {spacing}")
    h, w = gx.shape
    if method == "dst":
        margin = max(h, w) // 4 if pad is None else int(pad)
        if margin < 0:
            raise InputError(f"poisson: pad must be non-negative, got {pad}")
        # Grow the far margins so that the DST's internal FFT length 2(N+1) factors into small primes.
        extra_h = fft.next_fast_len(h + 2 * margin + 1, real=True) - (h + 2 * margin + 1)
        extra_w = fft.next_fast_len(w + 2 * margin + 1, real=True) - (w + 2 * margin + 1)
        widths = ((margin, margin + extra_h), (margin, margin + extra_w))
        z = _dst_solve(divergence(np.pad(gx, widths), np.pad(gy, widths)))[margin:margin + h, margin:margin + w]
    else:
        z = _dct_solve(divergence(gx, gy))
        border = np.concatenate([z[0], z[-1], z[:, 0], z[:, -1]])
        z = z - np.median(border)
    return z * spacing
