"""Analytic Jacobians of the improved edge solver against finite differences."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vtloc.frontends.edges import improved as ei
from vtloc.frontends.edges import projection as ep
from vtloc.frontends.edges.fit import EdgeFit
from vtloc.frontends.edges.images import EdgeImage
from vtloc.frontends.edges.tensor import DistanceTensor

K = np.array([[457.0, 0.0, 319.5], [0.0, 457.0, 239.5], [0.0, 0.0, 1.0]])


def _pose(rng):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(0, 0.3, 3)).as_matrix() @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [0.01, -0.005, 0.3]
    return T


def _numeric(f, T, eps=1e-6):
    cols = []
    for i in range(6):
        d = np.zeros(6)
        d[i] = eps
        cols.append((f(T @ ep.se3_exp(d)) - f(T @ ep.se3_exp(-d))) / (2 * eps))
    return np.stack(cols, axis=-1)


def test_se3_exp_matches_gtsam():
    gtsam = pytest.importorskip("gtsam")
    xi = np.array([0.3, -0.2, 0.1, 0.05, -0.02, 0.07])
    np.testing.assert_allclose(ep.se3_exp(xi), gtsam.Pose3.Expmap(xi).matrix(), atol=1e-12)


def test_projection_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    T = _pose(rng)
    pts = rng.uniform(-0.03, 0.03, (20, 3))
    _, _, J = ep.project_with_jacobian(pts, T, K)
    J_num = _numeric(lambda X: ep.project(pts, X, K), T)
    np.testing.assert_allclose(J, J_num, rtol=1e-5, atol=1e-4)   # px per unit twist


def test_linearize_agrees_with_the_separate_projection_and_angle():
    rng = np.random.default_rng(3)
    T = _pose(rng)
    pts = rng.uniform(-0.03, 0.03, (40, 3))
    dirs = rng.normal(size=(40, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    uv, J, angles = ep.linearize(pts, dirs, T, K)
    np.testing.assert_allclose(uv, ep.project(pts, T, K), atol=1e-9)
    np.testing.assert_allclose(J, ep.project_with_jacobian(pts, T, K)[2], atol=1e-9)
    np.testing.assert_allclose(angles, ep.projected_line_angle(pts, dirs, T, K), atol=1e-12)
    # the angle is that of the image segment between a point and a nearby one along its direction
    ends = ep.project(pts + 1e-6 * dirs, T, K) - uv
    expected = np.mod(np.arctan2(ends[:, 1], ends[:, 0]), np.pi)
    gap = np.abs(angles - expected)
    np.testing.assert_allclose(np.minimum(gap, np.pi - gap), 0.0, atol=1e-4)


def test_residual_jacobian_matches_finite_differences_on_a_line_edge():
    # A straight vertical edge: its distance field is linear in u beside the line, so the bilinear
    # lookup is differentiable there and ∇D · ∂u/∂ξ must equal the numeric derivative.
    h, w = 480, 640
    mask = np.zeros((h, w), bool)
    mask[100:400, 320] = True
    edges = EdgeImage(mask, np.full((h, w), np.pi / 2, np.float32), "color")
    tensor = DistanceTensor.build(edges, n_bins=8, truncate_px=30.0, blur_sigma_px=0.0)
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [0.0, 0.0, 0.3]
    rng = np.random.default_rng(1)
    # Object points that project 4–12 px either side of the line, rows 150–350, with vertical directions.
    u = 320 + rng.choice([-1, 1], 30) * rng.uniform(4, 12, 30)
    v = rng.uniform(150, 350, 30)
    z = 0.3
    cam = np.column_stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], np.full(30, z)])
    pts = (cam - T[:3, 3]) @ T[:3, :3]          # back to the object frame
    dirs = np.tile(T[:3, :3].T @ np.array([0.0, 1.0, 0.0]), (30, 1))
    angles = ep.projected_line_angle(pts, dirs, T, K)
    r, J = ep.residuals_and_jacobian(tensor, pts, dirs, T, K, angles)
    np.testing.assert_allclose(r, np.abs(u - 320), atol=0.1)  # the tensor reads the distance to the line
    J_num = _numeric(lambda X: tensor.lookup(ep.project(pts, X, K), angles)[0], T, eps=1e-7)
    np.testing.assert_allclose(J, J_num, rtol=0.02, atol=0.5)
    assert np.abs(J).max() > 100  # not trivially zero


def test_point_to_line_and_prior_jacobians_match_finite_differences():
    rng = np.random.default_rng(2)
    T = _pose(rng)
    up = np.array([0.1, -0.05, -1.0])
    up /= np.linalg.norm(up)
    fit = EdgeFit(None, None, K, 640, 480, ei.ImprovedSettings(), (up, np.radians(1.0)))
    r, J = fit.prior_terms(T)
    J_num = _numeric(lambda X: fit.prior_terms(X)[0], T)
    np.testing.assert_allclose(J, J_num, rtol=1e-5, atol=1e-6)
    assert r.shape == (2,) and np.abs(J[:, :3]).max() > 1.0 and np.all(J[:, 3:] == 0)
