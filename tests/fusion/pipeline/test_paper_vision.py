"""The paper's last visual estimate, the sequential touch's prior (fusion/paper_vision.py)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vtloc.frontends.core.poses import inverse, make_pose
from vtloc.frontends.edges.images import EdgeImage
from vtloc.fusion.pipeline.paper_vision import EdgeFrame, PaperVision
from vtloc.fusion.pipeline.settings import PipelineSettings


def _frame(stamp_ns, camera, edges, depth=None, up=(0.0, 0.0, -1.0), world_T_cam=None, K=None):
    K = np.diag([457.0, 457.0, 1.0]) if K is None else K   # blank frames fail before K matters
    return EdgeFrame(stamp_ns, camera, edges, K, depth, np.asarray(up, dtype=float), 0.3,
                     np.eye(4) if world_T_cam is None else world_T_cam)


def test_without_a_frame_there_is_no_estimate_and_it_says_why():
    result = PaperVision(edge_model=None).estimate()
    assert result.world_T_obj is None and "no edge frame" in result.reason
    assert result.as_dict()["valid"] is False


def test_rgbd_frames_are_tried_newest_first_then_the_other_cameras():
    blank = EdgeImage.invalid((480, 640), "color", "blank image")   # solves fail fast, naming the frame
    vision = PaperVision(edge_model=None)
    for stamp, camera in [(1, "wide"), (2, "rgbd"), (3, "wide"), (4, "rgbd"), (5, "rgbd"), (6, "rgbd")]:
        vision.offer(_frame(stamp, camera, blank))
    # three kept per camera: rgbd 6, 5, 4 (2 dropped), then wide 3, 1
    assert [(f.stamp_ns, f.camera) for f in vision.candidates()] == [(6, "rgbd"), (5, "rgbd"), (4, "rgbd"),
                                                                      (3, "wide"), (1, "wide")]
    result = vision.estimate()                     # at most three tries, all failing: no estimate, and why
    assert result.world_T_obj is None and (result.stamp_ns, result.camera) == (6, "rgbd")
    assert all(f"rgbd at {s}" in result.reason for s in (6, 5, 4)) and "wide" not in result.reason


def test_the_estimate_is_the_papers_solve_through_the_frames_kinematics(edge_scene):
    model = edge_scene.model
    edges = edge_scene.edges
    depth = edge_scene.depth_m
    up = edge_scene.up_cam
    K = edge_scene.K
    world_T_cam = make_pose(Rotation.from_rotvec([0.1, -0.2, 0.05]).as_matrix(), [0.4, -0.3, 0.35])
    vision = PaperVision(model)
    vision.offer(_frame(7, "rgbd", edges, depth, up, world_T_cam, K))
    vision.offer(_frame(8, "rgbd", EdgeImage.invalid((480, 640), "color", "blurred")))
    assert vision.result is None                     # nothing is solved before it is asked for
    result = vision.estimate()
    # the newest frame fails the method, so the one before it gives the estimate, and the reason says so
    assert result.world_T_obj is not None, result.reason
    assert result.stamp_ns == 7 and "rgbd at 8" in result.reason and "blurred" in result.reason
    cam_T_obj = inverse(world_T_cam) @ result.world_T_obj
    lateral_mm, along_mm, rot_deg = edge_scene.errors(cam_T_obj)
    # the paper's method at 0.32 m from the coarse step (its own test's bounds)
    assert lateral_mm < 1.5 and along_mm < 5.0 and rot_deg < 3.0, (lateral_mm, along_mm, rot_deg)
    assert result.solve_ms > 0
    # taken once: a later frame (even a newer RGB-D one) does not change it, and it is not solved again
    vision.offer(_frame(9, "rgbd", edges, depth, up, np.eye(4), K))
    assert vision.estimate() is result and vision.result is result


def test_an_unknown_sequential_prior_is_rejected_by_name():
    with pytest.raises(ValueError, match="'fused'"):
        PipelineSettings(sequential_prior="fused")
    assert PipelineSettings(sequential_prior="vision").sequential_prior == "vision"
