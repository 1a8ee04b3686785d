"""The improved edge pose solver on synthetic renders: accuracy, covariance, failures."""

from dataclasses import replace

import numpy as np
import pytest

from vtloc.frontends.edges import improved as ei
from vtloc.frontends.edges import projection as ep
from vtloc.frontends.edges.images import EdgeImage, color_edges
from vtloc.frontends.edges.model import EdgeModel


def test_from_the_coarse_step_the_pose_is_sub_millimetre(edge_scene):
    model = edge_scene.model
    edges = edge_scene.edges
    depth = edge_scene.depth_m
    up = edge_scene.up_cam
    K = edge_scene.K
    res = ei.solve(edges, K, model, depth_m=depth, up_cam=up, up_sigma_rad=np.radians(1.0))
    pose = res.pose
    assert pose.converged and pose.method == "improved", pose.reason
    lateral, along, rot = edge_scene.errors(pose.cam_T_obj)
    assert lateral < 1.0 and along < 3.0 and rot < 1.0, (lateral, along, rot)
    assert pose.inlier_fraction > 0.7
    assert res.solve_ms > 0 and res.iterations > 0


def test_from_a_perturbed_prior(edge_scene):
    model = edge_scene.model
    edges = edge_scene.edges
    truth = edge_scene.cam_T_obj
    up = edge_scene.up_cam
    K = edge_scene.K
    start = truth @ ep.se3_exp(np.array([0.04, -0.03, 0.05, 0.003, -0.004, 0.004]))   # ~4°, 6 mm
    pose = ei.estimate_pose(edges, K, model, prior=start, up_cam=up, up_sigma_rad=np.radians(1.0))
    assert pose.converged, pose.reason
    lateral, along, rot = edge_scene.errors(pose.cam_T_obj)
    assert lateral < 1.0 and along < 3.0 and rot < 1.0, (lateral, along, rot)


def test_without_the_up_prior_tilt_is_weak_and_the_covariance_says_so(edge_scene):
    model = edge_scene.model
    edges = edge_scene.edges
    truth = edge_scene.cam_T_obj
    K = edge_scene.K
    start = truth @ ep.se3_exp(np.array([0.04, -0.03, 0.05, 0.003, -0.004, 0.004]))
    pose = ei.estimate_pose(edges, K, model, prior=start)
    assert pose.converged, pose.reason
    lateral, _, _ = edge_scene.errors(pose.cam_T_obj)
    assert lateral < 1.0
    # In the camera frame: rotation about the optical axis (yaw) is sharp, tilts are weaker.
    R = pose.cam_T_obj[:3, :3]
    cov_rot_cam = R @ pose.cov[:3, :3] @ R.T
    assert min(cov_rot_cam[0, 0], cov_rot_cam[1, 1]) > 4 * cov_rot_cam[2, 2]


def test_covariance_is_valid_and_weakest_along_the_optical_axis(edge_scene):
    model = edge_scene.model
    edges = edge_scene.edges
    truth = edge_scene.cam_T_obj
    K = edge_scene.K
    pose = ei.estimate_pose(edges, K, model, prior=truth)
    cov = pose.cov
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    # translation block in the camera frame: depth (z) variance dominates the lateral ones
    R = pose.cam_T_obj[:3, :3]
    cov_t_cam = R @ cov[3:, 3:] @ R.T
    assert cov_t_cam[2, 2] > 3 * max(cov_t_cam[0, 0], cov_t_cam[1, 1])
    floor = ei.ImprovedSettings()
    assert np.linalg.eigvalsh(cov[:3, :3]).min() >= floor.floor_rot_rad**2 * 0.999


def test_failures_are_reported_not_bogus(edge_scene):
    model = edge_scene.model
    edges = edge_scene.edges
    truth = edge_scene.cam_T_obj
    K = edge_scene.K
    blank = EdgeImage.invalid((480, 640), "color", "blank image")
    pose = ei.estimate_pose(blank, K, model)
    assert not pose.converged and "blank" in pose.reason and np.isnan(pose.cam_T_obj).all()
    assert not ei.estimate_pose(edges, np.full((3, 3), np.nan), model).converged
    one_step = replace(ei.ImprovedSettings(), max_iterations=1, screen_iterations=1)
    far = truth @ ep.se3_exp(np.array([0.1, 0.0, 0.0, 0.01, 0.0, 0.0]))
    pose = ei.estimate_pose(edges, K, model, prior=far, settings=one_step)
    assert not pose.converged and "no convergence" in pose.reason
    assert not ei.estimate_pose(edges, K, model, up_cam=(np.nan, 0, 1), up_sigma_rad=0.01).converged


def test_a_procedural_object_from_the_library():
    from vtloc.frontends.core.rig import load_rig
    from vtloc.frontends.objects.library import load_object
    from vtloc.fusion.bench.edges import make_trial, pose_errors

    cam = load_rig().camera("rgbd")
    obj = load_object("glue_gun", relief=False)
    model = EdgeModel(obj.visual_mesh)
    trial = make_trial(model.mesh, cam, np.random.default_rng(3), 0.3)
    res = ei.solve(color_edges(trial.rgb), cam.K, model, depth_m=trial.depth_m, up_cam=trial.up_cam,
                   up_sigma_rad=np.radians(1.0))
    assert res.pose.converged, res.pose.reason
    err = pose_errors(res.pose.cam_T_obj, trial.cam_T_obj, res.pose.cov, obj.symmetry)
    assert err["lateral_m"] < 2e-3 and err["depth_m"] < 5e-3 and np.degrees(err["rot_rad"]) < 3.0, err


def test_predicted_decrease_is_exact_on_a_quadratic_and_positive_when_damped():
    from vtloc.frontends.edges.fit import _predicted_decrease

    rng = np.random.default_rng(4)
    J, b, x0 = rng.normal(size=(40, 6)), rng.normal(size=40), rng.normal(size=6)
    cost = lambda x: 0.5 * float(np.sum((J @ x - b) ** 2))   # noqa: E731
    H, g = J.T @ J, J.T @ (J @ x0 - b)
    for lam in (0.0, 1e-2, 10.0):
        delta = -np.linalg.solve(H + lam * np.diag(np.diag(H)), g)
        predicted = _predicted_decrease(H, g, delta)
        assert predicted > 0
        assert predicted == pytest.approx(cost(x0) - cost(x0 + delta), rel=1e-9)
