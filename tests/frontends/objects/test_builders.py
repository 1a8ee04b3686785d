"""The boolean-free solid builders behind the procedural objects: closed, correctly wound, exact volumes."""

from __future__ import annotations

import numpy as np
import pytest

from vtloc.frontends.objects.relief import (
    axis_samples,
    heightfield_solid,
    revolved_solid,
    rounded_end_width,
    trapezoid_wave,
)


def test_axis_samples_bands_and_breaks():
    s = axis_samples(-10.0, 10.0, 1.0, fine=((-2.0, 3.0, 0.1),), breaks=(5.05, 7.3))
    assert s[0] == -10.0 and s[-1] == 10.0 and np.all(np.diff(s) > 0)
    assert 5.05 in s and 7.3 in s
    band = s[(s >= -2.0) & (s <= 3.0)]
    assert np.max(np.diff(band)) <= 0.1 + 1e-12
    assert np.max(np.diff(s)) <= 1.0 + 1e-12
    assert np.min(np.diff(s)) >= 0.02        # near-duplicates merged


def test_flat_slab_volume_and_extents():
    s = axis_samples(-20.0, 20.0, 1.0, fine=((-3.0, 3.0, 0.2),))
    t = axis_samples(-5.0, 5.0, 0.5)
    slab = heightfield_solid(s, t, lambda X, Y: np.full(X.shape, 2.0))
    assert slab.is_watertight and slab.is_winding_consistent
    assert slab.volume == pytest.approx(40e-3 * 10e-3 * 2e-3, rel=1e-9)
    np.testing.assert_allclose(slab.extents, [0.04, 0.01, 0.002])
    swapped = heightfield_solid(s, t, lambda X, Y: np.full(X.shape, 2.0), transpose=True)
    assert swapped.is_watertight and swapped.volume == pytest.approx(slab.volume, rel=1e-9)
    np.testing.assert_allclose(swapped.extents, [0.01, 0.04, 0.002])


def test_shaped_footprint_volume():
    """A stadium footprint under a sloped top: the volume matches the integral within sampling error."""
    s = axis_samples(-30.0, 30.0, 0.25)
    t = np.linspace(-1.0, 1.0, 41)
    hw = np.maximum(rounded_end_width(s, -30.0, 30.0, 8.0, 8.0), 1e-3)
    mesh = heightfield_solid(s, t, lambda X, Y: 3.0 + 0.05 * X, t_lo=-hw, t_hi=hw)
    assert mesh.is_watertight and mesh.is_winding_consistent
    area = 44.0 * 16.0 + np.pi * 8.0**2                         # the stadium, mm²; the slope averages out
    assert mesh.volume * 1e9 == pytest.approx(area * 3.0, rel=2e-3)


def test_revolved_solid_volume_and_seam():
    n = 48
    rod = revolved_solid(np.linspace(0.0, 20.0, 21), n, lambda X, T: np.full(X.shape, 3.0), axis_z=3.0)
    assert rod.is_watertight and rod.is_winding_consistent
    polygon_area = n / 2 * 9.0 * np.sin(2 * np.pi / n)          # the inscribed n-gon, mm²
    assert rod.volume * 1e9 == pytest.approx(polygon_area * 20.0, rel=1e-9)
    assert rod.bounds[0, 2] == pytest.approx(0.0, abs=1e-12)    # resting on the table
    hexagon = revolved_solid(np.array([0.0, 4.0]), 12, lambda X, T: 5.0 / np.cos(np.mod(T + np.pi / 6, np.pi / 3)
                                                                                  - np.pi / 6), axis_z=5.0)
    assert hexagon.volume * 1e9 == pytest.approx(4.0 * 2 * np.sqrt(3) * 25.0, rel=1e-9)   # 10 mm across flats


def test_builders_reject_non_positive_sizes():
    with pytest.raises(ValueError, match="heights must be positive"):
        heightfield_solid(np.linspace(0, 1, 3), np.linspace(0, 1, 3), lambda X, Y: X - 0.5)
    with pytest.raises(ValueError, match="radii must be positive"):
        revolved_solid(np.linspace(0, 1, 3), 8, lambda X, T: np.zeros(X.shape), axis_z=1.0)


def test_trapezoid_wave_profile():
    p = np.linspace(0.0, 1.0, 8001, endpoint=False)
    w = trapezoid_wave(p, crest=0.125, root=0.25)
    assert w.min() == 0.0 and w.max() == 1.0
    assert np.mean(w == 1.0) == pytest.approx(0.125, abs=1e-3)
    assert np.mean(w == 0.0) == pytest.approx(0.25, abs=1e-3)
