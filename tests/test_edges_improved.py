"""The improved edge pose solver on synthetic renders (DESIGN §5.3): accuracy, covariance, failures."""

from dataclasses import replace

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from vtloc.frontends import edge_projection as ep
from vtloc.frontends import edges_improved as ei
from vtloc.frontends.edge_images import EdgeImage, color_edges
from vtloc.frontends.edge_model import EdgeModel
from vtloc.frontends.edge_render import shaded_view
from vtloc.frontends.poses import inverse, look_at

K = np.array([[457.0, 0.0, 319.5], [0.0, 457.0, 239.5], [0.0, 0.0, 1.0]])


def _l_prism():
    """An extruded L-shaped polygon, 60 × 40 mm and 12 mm high, resting on z = 0 (no symmetry)."""
    outline = np.array([(0, 0), (0.06, 0), (0.06, 0.015), (0.02, 0.015), (0.02, 0.04), (0, 0.04)])
    fan = np.array([(0, 1, 2), (0, 2, 3), (0, 3, 4), (0, 4, 5)])   # counter-clockwise, inside the L
    mesh = trimesh.creation.extrude_triangulation(outline, fan, 0.012)
    mesh.apply_translation([-0.03, -0.02, 0.0])
    return mesh


@pytest.fixture(scope="module")
def scene():
    mesh = _l_prism()
    model = EdgeModel(mesh)
    world_T_obj = np.eye(4)
    world_T_obj[:3, :3] = Rotation.from_euler("z", 20, degrees=True).as_matrix()
    world_T_cam = look_at([0.03, -0.02, 0.32], [0.005, 0.0, 0.0], up=(0.0, 1.0, 0.0))
    cam_T_obj = inverse(world_T_cam) @ world_T_obj
    rgb, depth = shaded_view(mesh, cam_T_obj, K, 640, 480)
    noisy = np.clip(rgb + np.random.default_rng(0).normal(0, 2.0, rgb.shape), 0, 255).astype(np.uint8)
    up_cam = world_T_cam[:3, :3].T @ [0.0, 0.0, 1.0]
    return model, color_edges(noisy), np.where(depth > 0, depth, np.nan), cam_T_obj, up_cam


def _errors(T, truth):
    dt = T[:3, 3] - truth[:3, 3]
    rot = Rotation.from_matrix(truth[:3, :3].T @ T[:3, :3]).magnitude()
    return np.linalg.norm(dt[:2]) * 1e3, abs(dt[2]) * 1e3, np.degrees(rot)


def test_from_the_coarse_step_the_pose_is_sub_millimetre(scene):
    model, edges, depth, truth, up = scene
    res = ei.solve(edges, K, model, depth_m=depth, up_cam=up, up_sigma_rad=np.radians(1.0))
    pose = res.pose
    assert pose.converged and pose.method == "improved", pose.reason
    lateral, along, rot = _errors(pose.cam_T_obj, truth)
    assert lateral < 1.0 and along < 3.0 and rot < 1.0, (lateral, along, rot)
    assert pose.inlier_fraction > 0.7
    assert res.solve_ms > 0 and res.iterations > 0


def test_from_a_perturbed_prior(scene):
    model, edges, _, truth, up = scene
    start = truth @ ep.se3_exp(np.array([0.04, -0.03, 0.05, 0.003, -0.004, 0.004]))   # ~4°, 6 mm
    pose = ei.estimate_pose(edges, K, model, prior=start, up_cam=up, up_sigma_rad=np.radians(1.0))
    assert pose.converged, pose.reason
    lateral, along, rot = _errors(pose.cam_T_obj, truth)
    assert lateral < 1.0 and along < 3.0 and rot < 1.0, (lateral, along, rot)


def test_without_the_up_prior_tilt_is_weak_and_the_covariance_says_so(scene):
    model, edges, _, truth, _ = scene
    start = truth @ ep.se3_exp(np.array([0.04, -0.03, 0.05, 0.003, -0.004, 0.004]))
    pose = ei.estimate_pose(edges, K, model, prior=start)
    assert pose.converged, pose.reason
    lateral, _, _ = _errors(pose.cam_T_obj, truth)
    assert lateral < 1.0
    # In the camera frame: rotation about the optical axis (yaw) is sharp, tilts are weaker.
    R = pose.cam_T_obj[:3, :3]
    cov_rot_cam = R @ pose.cov[:3, :3] @ R.T
    assert min(cov_rot_cam[0, 0], cov_rot_cam[1, 1]) > 4 * cov_rot_cam[2, 2]


def test_covariance_is_valid_and_weakest_along_the_optical_axis(scene):
    model, edges, _, truth, _ = scene
    pose = ei.estimate_pose(edges, K, model, prior=truth)
    cov = pose.cov
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    # translation block in the camera frame: depth (z) variance dominates the lateral ones
    R = pose.cam_T_obj[:3, :3]
    cov_t_cam = R @ cov[3:, 3:] @ R.T
    assert cov_t_cam[2, 2] > 3 * max(cov_t_cam[0, 0], cov_t_cam[1, 1])
    floor = ei.ImprovedSettings()
    assert np.linalg.eigvalsh(cov[:3, :3]).min() >= floor.floor_rot_rad**2 * 0.999


def test_failures_are_reported_not_bogus(scene):
    model, edges, _, truth, _ = scene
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
    from vtloc.frontends.rig import load_rig
    from vtloc.fusion.bench_edges import make_trial, pose_errors
    from vtloc.sim.object_library import load_object

    cam = load_rig().camera("rgbd")
    obj = load_object("glue_gun", relief=False)
    model = EdgeModel(obj.visual_mesh)
    trial = make_trial(model.mesh, cam, np.random.default_rng(3), 0.3)
    res = ei.solve(color_edges(trial.rgb), cam.K, model, depth_m=trial.depth_m, up_cam=trial.up_cam,
                   up_sigma_rad=np.radians(1.0))
    assert res.pose.converged, res.pose.reason
    err = pose_errors(res.pose.cam_T_obj, trial.cam_T_obj, res.pose.cov, obj.config.symmetry)
    assert err["lateral_m"] < 2e-3 and err["depth_m"] < 5e-3 and np.degrees(err["rot_rad"]) < 3.0, err


def test_predicted_decrease_is_exact_on_a_quadratic_and_positive_when_damped():
    from vtloc.frontends.edge_fit import _predicted_decrease

    rng = np.random.default_rng(4)
    J, b, x0 = rng.normal(size=(40, 6)), rng.normal(size=40), rng.normal(size=6)
    cost = lambda x: 0.5 * float(np.sum((J @ x - b) ** 2))   # noqa: E731
    H, g = J.T @ J, J.T @ (J @ x0 - b)
    for lam in (0.0, 1e-2, 10.0):
        delta = -np.linalg.solve(H + lam * np.diag(np.diag(H)), g)
        predicted = _predicted_decrease(H, g, delta)
        assert predicted > 0
        assert predicted == pytest.approx(cost(x0) - cost(x0 + delta), rel=1e-9)
