"""Poisson integration: exact scale on an analytic sphere cap, both solvers."""

import numpy as np
import pytest

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.gelsight import poisson

PIXMM = 0.0295


def sphere_cap(h=480, w=640, radius_mm=2.0, contact_mm=1.8, center=(330.0, 230.0)):
    v, u = np.mgrid[0:h, 0:w].astype(float)
    x, y = (u - center[0]) * PIXMM, (v - center[1]) * PIXMM
    rho2 = x * x + y * y
    inside = rho2 < contact_mm**2
    s = np.sqrt(np.clip(radius_mm**2 - rho2, 1e-12, None))
    z = np.where(inside, s - np.sqrt(radius_mm**2 - contact_mm**2), 0.0)
    return z, np.where(inside, -x / s, 0.0), np.where(inside, -y / s, 0.0)


@pytest.mark.parametrize("method", ["dst", "dct"])
def test_sphere_cap_peak_and_rms(method):
    z, gx, gy = sphere_cap()
    zr = poisson.integrate(gx, gy, method=method, spacing=PIXMM)
    assert zr.shape == z.shape
    peak_rel = abs(zr.max() - z.max()) / z.max()
    rms_px = np.sqrt(np.mean((zr - z) ** 2)) / PIXMM
    assert peak_rel < 0.01, f"{method}: peak off by {100 * peak_rel:.2f} %"
    assert rms_px < 0.5, f"{method}: RMS {rms_px:.3f} px"


def test_dst_result_does_not_depend_on_padding_much():
    z, gx, gy = sphere_cap(h=120, w=160, contact_mm=1.0, center=(80, 60), radius_mm=1.5)
    a = poisson.integrate(gx, gy, "dst", pad=20, spacing=PIXMM)
    b = poisson.integrate(gx, gy, "dst", pad=80, spacing=PIXMM)
    assert np.abs(a - b).max() < 0.01 * z.max()


def test_off_by_one_eigenvalues_would_be_caught():
    # The same solve with the common wrong DST eigenvalue index (k instead of k+1) misses the scale badly,
    # so the tolerance above really discriminates.
    z, gx, gy = sphere_cap(h=240, w=320, contact_mm=1.5, center=(160, 120))
    rhs = poisson.divergence(np.pad(gx, 80), np.pad(gy, 80))
    from scipy import fft

    h, w = rhs.shape
    ky = 2 * np.cos(np.pi * np.arange(h) / (h + 1)) - 2
    kx = 2 * np.cos(np.pi * np.arange(w) / (w + 1)) - 2
    den = ky[:, None] + kx[None, :]
    den[0, 0] = 1.0
    wrong = fft.idstn(fft.dstn(rhs, type=1, norm="ortho") / den, type=1, norm="ortho")[80:-80, 80:-80] * PIXMM
    right = poisson.integrate(gx, gy, "dst", pad=80, spacing=PIXMM)
    assert abs(right.max() - z.max()) / z.max() < 0.01
    assert abs(wrong.max() - z.max()) / z.max() > 0.05


def test_bad_input_raises():
    with pytest.raises(InputError):
        poisson.integrate(np.zeros((4, 4)), np.zeros((4, 5)))
    with pytest.raises(InputError):
        poisson.integrate(np.full((4, 4), np.nan), np.zeros((4, 4)))
    with pytest.raises(InputError):
        poisson.integrate(np.zeros((4, 4)), np.zeros((4, 4)), method="fft")
