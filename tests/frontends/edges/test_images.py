"""Observed edge images, the depth/colour hand-over and the distance tensor."""

import cv2
import numpy as np

from vtloc.frontends.core.rig import load_rig
from vtloc.frontends.edges.images import (
    HANDOVER_M,
    choose_source,
    color_edges,
    depth_edges,
    frame_edges,
)
from vtloc.frontends.edges.tensor import DistanceTensor


def _rectangle_image(h=120, w=160):
    img = np.zeros((h, w, 3), np.uint8)
    img[30:90, 40:120] = 200
    return img


def test_color_edges_find_the_outline_with_line_orientations():
    edges = color_edges(_rectangle_image())
    assert edges.valid and edges.source == "color"
    uv, ang = edges.points()
    left = np.abs(uv[:, 0] - 39.5) < 1.0
    top = np.abs(uv[:, 1] - 29.5) < 1.0
    assert left.sum() > 40 and top.sum() > 60
    # vertical edge lines have orientation π/2, horizontal ones 0 (mod π)
    assert np.median(np.abs(ang[left & ~top] - np.pi / 2)) < 0.05
    assert np.median(np.minimum(ang[top & ~left], np.pi - ang[top & ~left])) < 0.05


def test_subpixel_refinement_places_a_step_between_pixels():
    # An ideal step between columns 59 and 60, so the true edge lies at u = 59.5.
    img = np.zeros((60, 160), np.float64)
    img[:, 60:] = 200.0
    rgb = np.repeat(img[..., None], 3, axis=2).astype(np.uint8)
    edges = color_edges(rgb)
    pts, normals = edges.subpixel_points()
    rows = (pts[:, 1] > 10) & (pts[:, 1] < 50)
    near_left = rows & (np.abs(pts[:, 0] - 59.5) < 1.5)
    assert near_left.sum() > 20
    assert abs(np.median(pts[near_left, 0]) - 59.5) < 0.15      # Canny alone is ±0.5 px off
    assert np.all(np.abs(np.abs(normals[near_left, 0]) - 1.0) < 1e-3)


def test_bad_images_give_invalid_edges_with_reasons():
    assert "blank" in color_edges(np.zeros((48, 64, 3), np.uint8)).reason
    assert "differs" in color_edges(_rectangle_image(), expected_shape=(480, 640)).reason
    assert not color_edges(np.zeros((48, 64), np.float32)).valid
    nan_depth = np.full((48, 64), np.nan)
    assert not depth_edges(nan_depth).valid
    assert "differs" in depth_edges(np.ones((48, 64)), expected_shape=(480, 640)).reason


def test_depth_edges_mark_the_near_side_of_a_jump():
    d = np.full((100, 100), np.nan)
    d[20:80, 30:70] = 0.30              # object in front of an empty background
    d[40:60, 40:60] = 0.29              # a 10 mm step on top
    edges = depth_edges(d)
    assert edges.valid and edges.source == "depth"
    assert edges.mask[20, 50] and edges.mask[50, 30] and edges.mask[40, 50]
    assert not edges.mask[39, 50]       # the far side of the step is not marked
    assert not edges.mask[50, 50]


def test_handover_uses_depth_only_beyond_20cm_and_the_valid_range():
    assert HANDOVER_M == 0.20
    assert choose_source(0.35, True, 0.25) == "depth"
    assert choose_source(0.22, True, 0.25) == "color"      # inside the depth's minimum range
    assert choose_source(0.22, True, 0.0) == "depth"
    assert choose_source(0.18, True, 0.0) == "color"
    assert choose_source(0.40, False, 0.25) == "color"
    cam = load_rig().camera("rgbd")
    rgb = np.zeros((cam.height, cam.width, 3), np.uint8)
    rgb[200:280, 280:360] = 220
    bad_depth = np.full((cam.height, cam.width), np.nan)   # no returns: falls back to colour
    assert frame_edges(rgb, bad_depth, 0.35, cam).source == "color"


def test_wide_camera_images_are_undistorted_before_edges():
    cam = load_rig().camera("wide")
    rgb = np.zeros((cam.height, cam.width, 3), np.uint8)
    cv2.rectangle(rgb, (100, 80), (540, 400), (255, 255, 255), -1)
    edges = frame_edges(rgb, None, 0.3, cam)
    assert edges.valid
    # barrel distortion correction moves the corners outward
    _, u = np.nonzero(edges.mask)
    assert u.min() < 100 and u.max() > 540


def test_distance_tensor_reads_distance_gradient_and_nearest_edge():
    h, w = 120, 160
    mask = np.zeros((h, w), bool)
    mask[20:100, 80] = True                                   # a vertical line at u = 80
    angle = np.full((h, w), np.pi / 2, np.float32)
    from vtloc.frontends.edges.images import EdgeImage

    t = DistanceTensor.build(EdgeImage(mask, angle, "color"), n_bins=8, truncate_px=10.0,
                             orientation_penalty_px=4.0, blur_sigma_px=0.0)
    uv = np.array([[85.0, 60.0], [77.5, 60.0], [120.0, 60.0]])
    d, g = t.lookup(uv, np.full(3, np.pi / 2))
    np.testing.assert_allclose(d, [5.0, 2.5, 10.0], atol=0.05)   # the last is truncated
    np.testing.assert_allclose(g[0], [1.0, 0.0], atol=0.05)
    np.testing.assert_allclose(g[2], [0.0, 0.0], atol=1e-6)
    # one bin away in orientation costs the penalty; a perpendicular orientation is truncated
    d_off, _ = t.lookup(uv[:1], np.array([np.pi / 2 + np.pi / 8]))
    np.testing.assert_allclose(d_off, [5.0 + 4.0], atol=0.05)
    d_perp, _ = t.lookup(uv[:1], np.array([0.0]))
    np.testing.assert_allclose(d_perp, [10.0], atol=1e-6)
    q, n, found = t.nearest_edges(uv[:2], np.full(2, np.pi / 2), max_px=6.0)
    assert found.all()
    np.testing.assert_allclose(q[:, 0], [80.0, 80.0], atol=1e-9)
    np.testing.assert_allclose(np.abs(n[:, 0]), [1.0, 1.0], atol=1e-6)
    assert not t.nearest_edges(uv[2:], np.array([np.pi / 2]), max_px=6.0)[2][0]


def test_outline_of_a_shaded_curved_object_is_not_pulled_inward():
    # Background 0, then a limb-darkened ramp (60, 100, 140, 180, 200...) starting at column 60: the
    # gradient peak sits inside, but the outline is the step between columns 59 and 60 (u = 59.5).
    img = np.zeros((60, 160), np.float64)
    img[:, 60:] = 200.0
    img[:, 60:64] = [60.0, 100.0, 140.0, 180.0]
    rgb = np.repeat(img[..., None], 3, axis=2).astype(np.uint8)
    pts, _ = color_edges(rgb).subpixel_points()
    rows = (pts[:, 1] > 10) & (pts[:, 1] < 50) & (np.abs(pts[:, 0] - 60) < 3)
    assert rows.sum() > 20
    assert abs(np.median(pts[rows, 0]) - 59.5) < 0.15
