"""Analytic Jacobians of the height-map residuals against finite differences, and against re-rendering."""

import numpy as np
import pytest

from vtloc.frontends.core.rig import GelSightConfig
from vtloc.frontends.gelsight.view import GelRenderer, GelView, crop_to_view
from vtloc.frontends.tactile.heightmap import HeightModel, linearize, measured_points
from vtloc.frontends.tactile.info import retract
from vtloc.frontends.tactile.inputs import at_level, check_touch
from vtloc.sim.standins.tactile_patches import make_patch, touch, touching_pose

CFG = GelSightConfig()


@pytest.fixture(scope="module")
def textured_setup():
    mesh = make_patch("textured", seed=3)
    T_true = touching_pose(mesh, CFG, press_mm=0.6, rotvec_deg=(2.0, -1.5, 4.0), offset_mm=(0.5, -0.8))
    maps = touch(mesh, T_true, CFG, depth_noise_mm=0.0, normal_noise=0.0, blur_px=0.0)
    base, reason = check_touch(maps.depth_mm, maps.normals, maps.mask, CFG)
    assert base is not None, reason
    lv = at_level(base, CFG, 2)
    u0, v0, w, h = lv.bbox()
    crop = lv.view.crop(u0, v0, w, h)
    view = GelView(w + 20, h + 20, crop.pixmm, crop.cx_mm, crop.cy_mm)
    renderer = GelRenderer(crop_to_view(mesh, T_true, base.view.crop(*base.bbox()), 3.0))
    pts, nrm = measured_points(lv, 800)
    return renderer, view, T_true, pts, nrm


def _residuals(model, T, pts, nrm, rows):
    lin = linearize(model, T, pts, nrm, jacobians=False)
    full_d = np.full(len(pts), np.nan)
    full_n = np.full((len(pts), 3), np.nan)
    full_d[lin.used], full_n[lin.used] = lin.r_d, lin.r_n
    return full_d[rows], full_n[rows]


def test_depth_jacobian_matches_central_differences(textured_setup):
    renderer, view, T_true, pts, nrm = textured_setup
    # Reference map at a pose off the linearization point, so the T0 ≠ T path is exercised.
    T0 = retract(T_true, np.array([0.004, -0.003, 0.01, 2e-4, -1e-4, 5e-5]))
    model = HeightModel.render(renderer, T0, view)
    lin = linearize(model, T_true, pts, nrm)
    rows = np.flatnonzero(lin.used)
    J_fd_d, _ = _fd_jacobians(model, T_true, pts, nrm, rows)
    good = np.all(np.isfinite(J_fd_d), axis=1)
    assert good.mean() > 0.95
    # Depth: point-to-plane is exact where the residual vanishes; at the truth it is a few µm.
    err = np.abs(lin.J_d[good] - J_fd_d[good])
    scale = np.abs(J_fd_d[good]).max(axis=0)
    # In-plane columns carry the bilinear map's slope against the facet normal: a few % per point.
    assert np.median(err / scale, axis=0).max() < 0.05
    assert np.linalg.norm(lin.J_d[good] - J_fd_d[good]) < 0.08 * np.linalg.norm(J_fd_d[good])


def _fd_jacobians(model, T, pts, nrm, rows):
    steps = np.array([1e-4, 1e-4, 1e-4, 1e-6, 1e-6, 1e-6])  # rad, m
    J_d = np.zeros((len(rows), 6))
    J_n = np.zeros((len(rows), 3, 6))
    for k in range(6):
        e = np.zeros(6)
        e[k] = steps[k]
        dp, np_ = _residuals(model, retract(T, e), pts, nrm, rows)
        dm, nm = _residuals(model, retract(T, -e), pts, nrm, rows)
        J_d[:, k] = (dp - dm) / (2 * steps[k])
        J_n[:, :, k] = (np_ - nm) / (2 * steps[k])
    return J_d, J_n


def test_normal_jacobian_is_exact_on_a_plane():
    """Where the normal field is constant (no slide), the normal rows are the whole derivative."""
    mesh = make_patch("flat")
    T = touching_pose(mesh, CFG, press_mm=0.5, rotvec_deg=(3.0, -2.0, 10.0))
    maps = touch(mesh, T, CFG, depth_noise_mm=0.0, normal_noise=0.0, blur_px=0.0)
    base, _ = check_touch(maps.depth_mm, maps.normals, maps.mask, CFG)
    lv = at_level(base, CFG, 3)
    renderer = GelRenderer(crop_to_view(mesh, T, lv.view, 2.0))
    model = HeightModel.render(renderer, T, lv.view)
    pts, nrm = measured_points(lv, 400)
    T_lin = retract(T, np.array([0.01, 0.005, -0.02, 1e-4, 2e-4, 3e-5]))
    lin = linearize(model, T_lin, pts, nrm)
    rows = np.flatnonzero(lin.used)
    J_d, J_n = _fd_jacobians(model, T_lin, pts, nrm, rows)
    assert np.allclose(lin.J_n, J_n, atol=1e-6 * np.abs(J_n).max() + 1e-9)
    # On a plane the point-to-plane depth Jacobian is exact anywhere, not only at zero residual.
    assert np.allclose(lin.J_d, J_d, rtol=1e-4, atol=1e-4 * np.abs(J_d).max())


def test_height_model_predicts_a_fresh_render(textured_setup):
    """The residual against a map rendered at T0 equals the residual against a map rendered at T."""
    renderer, view, T_true, pts, nrm = textured_setup
    T = retract(T_true, np.array([0.01, -0.012, 0.02, 3e-4, -2e-4, 1e-4]))
    far = linearize(HeightModel.render(renderer, T_true, view), T, pts, nrm, jacobians=False)
    near = linearize(HeightModel.render(renderer, T, view), T, pts, nrm, jacobians=False)
    both = far.used & near.used
    d_far = np.full(len(pts), np.nan)
    d_near = np.full(len(pts), np.nan)
    d_far[far.used], d_near[near.used] = far.r_d, near.r_d
    assert both.mean() > 0.9
    assert np.median(np.abs(d_far[both] - d_near[both])) < 2e-3          # mm
    assert np.abs(d_near[both]).max() > 0.05                               # the offset is really seen
