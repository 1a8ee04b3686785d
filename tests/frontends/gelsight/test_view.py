"""GelSight-view rendering: orthographic depth, exact face normals, pyramid levels and windows."""

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from vtloc.frontends.core.render import orthographic_depth
from vtloc.frontends.core.rig import GelSightConfig
from vtloc.frontends.gelsight.view import GelView, downsample, indentation_mm, render_gel_geometry

CFG = GelSightConfig()


@pytest.fixture(scope="module")
def tilted_plate():
    plate = trimesh.creation.box(extents=[0.05, 0.05, 0.002])
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xy", [10, -5], degrees=True).as_matrix()
    T[:3, 3] = [0.0, 0.0, 0.026]
    return plate, T


def test_sphere_depth_and_normals_match_the_analytic_cap():
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.002)
    T = np.eye(4)
    T[:3, 3] = [0.001, 0.0005, 0.026]
    geo = render_gel_geometry(sphere, T, CFG, level=1)
    x, y = geo.view.xy_mm()
    c = T[:3, 3] * 1000
    r2 = (x - c[0]) ** 2 + (y - c[1]) ** 2
    inner = geo.hit & (r2 < 1.8**2)
    z_true = c[2] - np.sqrt(np.maximum(4.0 - r2, 0.0))
    # An icosphere is faceted: its chords sag at most r(1 − cos(θ/2)) ≈ 2 µm below the sphere.
    assert np.abs(geo.z_mm[inner] - z_true[inner]).max() < 3e-3
    n_true = np.stack([x - c[0], y - c[1], z_true - c[2]], axis=-1) / 2.0
    ang = np.degrees(np.arccos(np.clip(np.sum(geo.normals[inner] * n_true[inner], axis=-1), -1, 1)))
    assert ang.max() < 2.0 and np.median(ang) < 0.8
    assert np.all(geo.normals[geo.hit][:, 2] < 0)  # sensor-facing
    assert not geo.hit[r2 > 2.1**2].any()
    assert np.isnan(geo.z_mm[~geo.hit]).all()


def test_plane_depth_is_exact_and_agrees_with_orthographic_depth(tilted_plate):
    plate, T = tilted_plate
    geo = render_gel_geometry(plate, T, CFG)
    x, y = geo.view.xy_mm()
    R = T[:3, :3]
    n = R @ [0, 0, -1.0]
    p0 = (R @ [0, 0, -0.001] + T[:3, 3]) * 1000
    z_true = p0[2] - (n[0] * (x - p0[0]) + n[1] * (y - p0[1])) / n[2]
    assert geo.hit.all()
    assert np.abs(geo.z_mm - z_true).max() < 1e-5
    # render.orthographic_depth (the shared helper) is right too, to depth-buffer precision.
    d = orthographic_depth(plate, T, CFG.width, CFG.height, CFG.pixmm)
    assert np.abs(d * 1000 - z_true).max() < 1e-3
    assert np.allclose(geo.normals.reshape(-1, 3), n, atol=1e-6)


def test_levels_and_windows_line_up_with_level_zero(tilted_plate):
    plate, T = tilted_plate
    full = render_gel_geometry(plate, T, CFG)
    for level in (1, 3):
        coarse = render_gel_geometry(plate, T, CFG, level=level)
        assert coarse.z_mm.shape == (CFG.height >> level, CFG.width >> level)
        assert np.abs(coarse.z_mm - downsample(full.z_mm, level)).max() < 1e-5
    win = render_gel_geometry(plate, T, CFG, roi=(100, 50, 64, 32))
    assert np.abs(win.z_mm - full.z_mm[50:82, 100:164]).max() < 1e-5
    with pytest.raises(Exception, match="leaves"):
        GelView.from_config(CFG).crop(600, 0, 64, 32)


def test_indentation_is_clipped_and_zero_without_hit():
    z = np.array([[24.5, 25.2], [np.nan, 24.9]], dtype=np.float32)
    ind = indentation_mm(z, 25.0)
    assert np.allclose(ind, [[0.5, 0.0], [0.0, 0.1]], atol=1e-6)
