"""The paper's edge method (sparse cost, then the dense directional chamfer) on a synthetic render."""

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from vtloc.frontends.edges import paper as edges_paper
from vtloc.frontends.edges.coarse import coarse_poses
from vtloc.frontends.edges.images import EdgeImage
from vtloc.frontends.edges.model import EdgeModel


def test_paper_method_refines_the_coarse_guess_within_a_bounded_budget(edge_scene):
    model = edge_scene.model
    edges = edge_scene.edges
    depth = edge_scene.depth_m
    truth = edge_scene.cam_T_obj
    up = edge_scene.up_cam
    K = edge_scene.K
    settings = replace(edges_paper.PaperSettings(), sparse_iterations=3, dense_iterations=2)
    res = edges_paper.solve(edges, K, model, depth_m=depth, up_cam=up, settings=settings)
    pose = res.pose
    assert pose.method == "paper" and pose.converged, pose.reason
    coarse = min(coarse_poses(edges, K, model, depth_m=depth, up_cam=up),
                 key=lambda T: Rotation.from_matrix(truth[:3, :3].T @ T[:3, :3]).magnitude())
    lateral0, _, _ = edge_scene.errors(coarse)
    lateral, along, rot = edge_scene.errors(pose.cam_T_obj)
    assert lateral < max(1.5, lateral0) and along < 5.0 and rot < 3.0, (lateral, along, rot, lateral0)
    # every probe is a render: the budget bounds them
    assert 10 < res.renders < 2 * (1 + 3 * 9) + 1 + 2 * 15 + 2
    # the fixed covariance it reports is a valid 6×6 in the object-frame tangent
    assert np.all(np.linalg.eigvalsh(pose.cov) > 0)


def test_paper_method_reports_bad_input_as_invalid(edge_scene):
    model, K = EdgeModel(edge_scene.mesh), edge_scene.K
    blank = EdgeImage.invalid((480, 640), "color", "blank image")
    pose = edges_paper.estimate_pose(blank, K, model)
    assert not pose.converged and "blank" in pose.reason
    assert not edges_paper.estimate_pose(blank, np.eye(2), model).converged


def test_as_a_factor_the_papers_pose_carries_its_final_curvature(edge_scene):
    settings = replace(edges_paper.PaperSettings(), sparse_iterations=3, dense_iterations=2, covariance="curvature")
    res = edges_paper.solve(edge_scene.edges, edge_scene.K, edge_scene.model, depth_m=edge_scene.depth_m,
                            up_cam=edge_scene.up_cam, settings=settings)
    fixed = edges_paper.solve(edge_scene.edges, edge_scene.K, edge_scene.model, depth_m=edge_scene.depth_m,
                              up_cam=edge_scene.up_cam, settings=replace(settings, covariance="fixed"))
    assert res.pose.converged, res.pose.reason
    np.testing.assert_array_equal(res.pose.cam_T_obj, fixed.pose.cam_T_obj)    # the same descent ...
    assert res.renders == fixed.renders + 13                                    # ... and 13 renders more
    assert res.curvature is not None and res.curvature.rank >= 3 and fixed.curvature is None
    assert np.all(np.linalg.eigvalsh(res.pose.cov) > 0) and not np.allclose(res.pose.cov, fixed.pose.cov)


def test_an_unknown_covariance_kind_is_refused_by_name():
    import pytest

    with pytest.raises(ValueError, match="'honest'"):
        edges_paper.PaperSettings(covariance="honest")
