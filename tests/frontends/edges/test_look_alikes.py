"""The table and the depth as checks on edge fits: what tells the object from a look-alike beside it.

The scene is the L prism (12 mm high, resting on the table at world z = 0 with world_T_obj = I), so the
table in the camera frame follows from the true cam_T_obj alone.
"""

import numpy as np
import pytest

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.core.poses import inverse
from vtloc.frontends.edges import improved as ei
from vtloc.frontends.edges.depth_check import DepthCheck, table_depth_scale
from vtloc.frontends.edges.projection import se3_exp
from vtloc.frontends.edges.table import TablePlane, off_table, rest_gap_m, rest_gap_sigma_m


def _table(scene, table_z_m=0.0, tolerance_m=0.005, sigmas=0.0):
    return TablePlane.from_world(inverse(scene.cam_T_obj), table_z_m, tolerance_m, sigmas)


def _depth(scene, depth_m, **kw):
    return DepthCheck(scene.K, depth_m, _table(scene), **kw)


def _lifted(scene, dz_m):
    """The true pose raised by dz_m along the world's z (the table's normal)."""
    world_T_obj = np.eye(4)
    world_T_obj[2, 3] = dz_m
    return scene.cam_T_obj @ world_T_obj


def test_the_true_pose_rests_on_the_table_and_a_lifted_or_sunk_one_does_not(edge_scene):
    table = _table(edge_scene)
    assert rest_gap_m(edge_scene.mesh, edge_scene.cam_T_obj, table) == pytest.approx(0.0, abs=1e-9)
    assert off_table(edge_scene.mesh, edge_scene.cam_T_obj, table) == ""
    assert rest_gap_m(edge_scene.mesh, _lifted(edge_scene, 0.03), table) == pytest.approx(0.03, abs=1e-9)
    assert "30 mm above" in off_table(edge_scene.mesh, _lifted(edge_scene, 0.03), table)
    assert "8 mm below" in off_table(edge_scene.mesh, _lifted(edge_scene, -0.008), table)
    assert off_table(edge_scene.mesh, _lifted(edge_scene, 0.004), table) == ""     # within the tolerance
    assert off_table(edge_scene.mesh, _lifted(edge_scene, 0.03), None) == ""       # no table, no check


def test_the_gap_sigma_matches_sampled_poses(edge_scene):
    """``rest_gap_sigma_m`` against the spread of the gap over poses drawn from the covariance (right
    perturbation, [ω, v]); the pose is tilted so that one corner is the lowest point."""
    tilt = np.eye(4)
    tilt[:3, :3] = se3_exp(np.array([0.3, -0.2, 0.1, 0, 0, 0]))[:3, :3]
    T = edge_scene.cam_T_obj @ tilt
    table = _table(edge_scene, table_z_m=-0.05)
    rng = np.random.default_rng(11)
    A = rng.normal(size=(6, 6))
    S = np.diag([3e-3] * 3 + [1e-3] * 3)                 # about 0.2° and 1 mm, correlated
    cov = S @ (A @ A.T / 6.0) @ S + np.diag([1e-6] * 3 + [1e-7] * 3)
    xi = rng.multivariate_normal(np.zeros(6), cov, size=4000)
    gaps = [rest_gap_m(edge_scene.mesh, T @ se3_exp(x), table) for x in xi]
    sigma = rest_gap_sigma_m(edge_scene.mesh, T, cov, table)
    assert sigma > 1e-4
    assert np.std(gaps) == pytest.approx(sigma, rel=0.06)
    with pytest.raises(InputError, match="cov"):
        rest_gap_sigma_m(edge_scene.mesh, T, np.eye(3), table)


def test_a_fit_whose_own_sigma_covers_the_gap_stays_on_the_table(edge_scene):
    table = _table(edge_scene, table_z_m=-0.03, sigmas=3.0)
    big = np.diag([1e-6] * 3 + [0.02 ** 2] * 3)        # 20 mm σ in every direction: 3σ covers 30 mm
    small = np.diag([1e-6] * 3 + [0.001 ** 2] * 3)
    assert off_table(edge_scene.mesh, edge_scene.cam_T_obj, table, big) == ""
    assert "30 mm above" in off_table(edge_scene.mesh, edge_scene.cam_T_obj, table, small)
    assert "30 mm above" in off_table(edge_scene.mesh, edge_scene.cam_T_obj, table)     # no covariance


def test_the_depth_agrees_with_the_truth_and_sees_a_taller_look_alike(edge_scene):
    check = _depth(edge_scene, edge_scene.depth_m)
    gap_m, range_m = check.disagreement_m(edge_scene.mesh, edge_scene.cam_T_obj)
    assert abs(gap_m) < 1e-3 and 0.25 < range_m < 0.35
    assert check.disagrees(edge_scene.mesh, edge_scene.cam_T_obj) == ""
    # a box 30 mm taller stands where the fit lays the prism: the depth sees its top that much higher
    taller = _depth(edge_scene, edge_scene.depth_m - 0.03)
    gap_m, _ = taller.disagreement_m(edge_scene.mesh, edge_scene.cam_T_obj)
    assert gap_m == pytest.approx(0.03, abs=2e-3)
    assert "mm higher than the fit's" in taller.disagrees(edge_scene.mesh, edge_scene.cam_T_obj)
    # where nothing is measured the check cannot tell, and says nothing
    blind = _depth(edge_scene, np.full_like(edge_scene.depth_m, np.nan))
    assert blind.disagreement_m(edge_scene.mesh, edge_scene.cam_T_obj) is None
    assert blind.disagrees(edge_scene.mesh, edge_scene.cam_T_obj) == ""


def test_the_depth_of_another_camera_checks_a_colour_only_fit(edge_scene):
    """A fit in a colour-only camera is carried into the depth camera's frame (``depth_cam_T_cam``)."""
    from vtloc.frontends.core.poses import make_pose

    depth_cam_T_cam = make_pose(np.eye(3), [0.04, 0.0, 0.0])      # the colour camera 4 cm beside the depth one
    cam_T_obj = inverse(depth_cam_T_cam) @ edge_scene.cam_T_obj    # the same pose, in the colour camera
    check = _depth(edge_scene, edge_scene.depth_m, depth_cam_T_cam=depth_cam_T_cam)
    gap_m, _ = check.disagreement_m(edge_scene.mesh, cam_T_obj)
    assert abs(gap_m) < 1e-3
    assert check.disagrees(edge_scene.mesh, cam_T_obj) == ""
    taller = _depth(edge_scene, edge_scene.depth_m - 0.03, depth_cam_T_cam=depth_cam_T_cam)
    assert "mm higher than the fit's" in taller.disagrees(edge_scene.mesh, cam_T_obj)
    with pytest.raises(InputError, match="depth_cam_T_cam"):
        _depth(edge_scene, edge_scene.depth_m, depth_cam_T_cam=np.eye(3))


def test_a_partial_occlusion_does_not_decide_the_depth_check(edge_scene):
    depth = edge_scene.depth_m.copy()
    covered = np.random.default_rng(4).random(depth.shape) < 0.3
    depth[covered] -= 0.05               # cables and fingers over 30 % of the pixels, 5 cm nearer
    check = _depth(edge_scene, depth)
    gap_m, _ = check.disagreement_m(edge_scene.mesh, edge_scene.cam_T_obj)
    assert abs(gap_m) < 1e-3                       # the median follows the visible majority
    assert check.disagrees(edge_scene.mesh, edge_scene.cam_T_obj) == ""
    depth[np.random.default_rng(5).random(depth.shape) < 0.5] -= 0.05   # now most points are hidden
    assert _depth(edge_scene, depth).disagrees(edge_scene.mesh, edge_scene.cam_T_obj) != ""


def test_solve_keeps_the_object_on_the_table(edge_scene):
    s = edge_scene
    kwargs = dict(depth_m=s.depth_m, up_cam=s.up_cam, up_sigma_rad=np.radians(1.0))
    ok = ei.solve(s.edges, s.K, s.model, table=_table(s), depth_check=_depth(s, s.depth_m), **kwargs)
    assert ok.pose.converged, ok.pose.reason
    lateral, along, rot = s.errors(ok.pose.cam_T_obj)
    assert lateral < 1.0 and along < 3.0 and rot < 1.0
    # a table 30 mm lower than the prism's base: every fit of the prism now floats above it
    low = ei.solve(s.edges, s.K, s.model, table=_table(s, table_z_m=-0.03), **kwargs)
    assert not low.pose.converged and low.pose.reason == ei.OFF_TABLE
    # the fit's own range σ is a few millimetres here: 3σ does not cover 30 mm, a huge multiple does, and
    # the fit finished early for the check is the measurement itself
    assert ei.solve(s.edges, s.K, s.model, table=_table(s, table_z_m=-0.03, sigmas=3.0),
                    **kwargs).pose.reason == ei.OFF_TABLE
    wide = ei.solve(s.edges, s.K, s.model, table=_table(s, table_z_m=-0.03, sigmas=1e4), **kwargs)
    free = ei.solve(s.edges, s.K, s.model, **kwargs)
    assert wide.pose.converged and np.allclose(wide.pose.cam_T_obj, free.pose.cam_T_obj, atol=1e-12)
    assert np.allclose(wide.pose.cov, free.pose.cov, rtol=1e-9)
    # a depth that sees a surface 30 mm higher everywhere: no fit agrees with it
    near = ei.solve(s.edges, s.K, s.model, depth_check=_depth(s, s.depth_m - 0.03), **kwargs)
    assert not near.pose.converged and near.pose.reason == ei.DEPTH_DISAGREES


@pytest.mark.parametrize("bad", [
    dict(up_cam=(0.0, 0.0, 0.0), height_m=0.3, tolerance_m=0.01),
    dict(up_cam=(0.0, 0.0, 1.0), height_m=float("nan"), tolerance_m=0.01),
    dict(up_cam=(0.0, 0.0, 1.0), height_m=0.3, tolerance_m=0.0),
    dict(up_cam=(0.0, 0.0, 1.0), height_m=0.3, tolerance_m=0.01, sigmas=-1.0),
])
def test_a_bad_table_is_refused_by_name(bad):
    with pytest.raises(InputError, match="TablePlane"):
        TablePlane(np.asarray(bad.pop("up_cam")), **bad)


FLOOR = TablePlane(np.array([0.0, 0.0, -1.0]), 0.5, 0.01)


@pytest.mark.parametrize("bad", [
    dict(table=FLOOR, K=np.eye(2), depth_m=np.ones((4, 4))),
    dict(table=FLOOR, K=np.eye(3), depth_m=np.ones(4)),
    dict(table=FLOOR, K=np.eye(3), depth_m=np.ones((4, 4)), tolerance_m=-1.0),
    dict(table=FLOOR, K=np.eye(3), depth_m=np.ones((4, 4)),
         tolerance_rel=float("nan")),
    dict(table="the floor", K=np.eye(3), depth_m=np.ones((4, 4))),
])
def test_a_bad_depth_check_is_refused_by_name(bad):
    with pytest.raises(InputError, match="DepthCheck"):
        DepthCheck(**bad)


def test_the_depth_scale_comes_from_the_table_despite_clutter():
    K = np.array([[450.0, 0.0, 320.0], [0.0, 450.0, 240.0], [0.0, 0.0, 1.0]])
    tilt = np.radians(10.0)
    up_cam = np.array([0.0, np.sin(tilt), -np.cos(tilt)])       # the camera looks down, tilted 10°
    v, u = np.mgrid[0:480, 0:640]
    rays = np.stack([(u - 320.0) / 450.0, (v - 240.0) / 450.0, np.ones(u.shape)], axis=-1)
    table_m = -0.6 / (rays @ up_cam)                             # 0.6 m above the table
    depth = 1.02 * table_m                                       # a camera that reads 2 % long
    depth[100:250, 200:400] -= 0.04                              # a box on the table, 4 cm tall
    depth[::7, ::5] = np.nan                                     # holes
    table = TablePlane(up_cam, 0.6, 0.01)
    assert table_depth_scale(K, depth, table) == pytest.approx(1.02, abs=1e-3)
    assert table_depth_scale(K, np.full_like(depth, np.nan), table) is None
    with pytest.raises(InputError, match="scale"):
        DepthCheck(K, depth, table, scale=float("nan"))


def test_a_surface_seen_lower_than_the_fit_is_no_verdict(edge_scene):
    """A stereo camera blends a thin or narrow part into the table: seen lower, it is still the object."""
    blended = _depth(edge_scene, edge_scene.depth_m + 0.03)
    gap_m, _ = blended.disagreement_m(edge_scene.mesh, edge_scene.cam_T_obj)
    assert gap_m < -0.02
    assert blended.disagrees(edge_scene.mesh, edge_scene.cam_T_obj) == ""
