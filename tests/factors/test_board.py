"""The board-view reprojection factor: zero error at the truth, OpenCV's projection, Jacobians against
numerical derivatives (with and without distortion), and shape guards."""

import cv2
import gtsam
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vtloc.factors.board import board_view_factor, distort, project
from vtloc.factors.custom import FactorShapeError
from vtloc.factors.jacobian_check import max_relative_jacobian_error, whitened_error
from vtloc.factors.pose3 import to_pose3
from vtloc.frontends.core.poses import inverse, make_pose

DIST = np.array([-0.28, 0.07, 0.001, -0.002, 0.0])


def _scene(rng):
    """A board 0.3 m below a hand camera, a tilted hand and a mount, and the corners' true pixels."""
    corners = np.array([[x, y, 0.0] for x in np.arange(1, 6) * 0.03 for y in np.arange(1, 4) * 0.03])
    B = make_pose(Rotation.from_rotvec([np.pi, 0, 0.2]).as_matrix(), [0.45, 0.06, 0.0])
    H = make_pose(Rotation.from_rotvec([np.pi + 0.2, 0.1, 0.1]).as_matrix(), [0.5, 0.0, 0.32])
    X = make_pose(Rotation.from_rotvec(rng.normal(scale=0.02, size=3)).as_matrix(), [0.06, 0.0, -0.04])
    K = np.array([457.0, 455.0, 320.5, 238.0])
    cam = (inverse(H @ X) @ B @ np.c_[corners, np.ones(len(corners))].T).T[:, :3]
    return corners, B, H, X, K, cam


def _values(B, H, X, K):
    v = gtsam.Values()
    for k, T in enumerate((B, H, X)):
        v.insert(k, to_pose3(T))
    v.insert(3, np.asarray(K, dtype=np.float64))
    return v


@pytest.mark.parametrize("dist", [np.zeros(5), DIST, np.array([-0.2, 0.05, 0.0, 0.0, 0.01, 0.02, -0.01, 0.003])])
def test_zero_at_truth_matches_opencv_and_jacobians_match_numerical(dist):
    rng = np.random.default_rng(3)
    corners, B, H, X, K, cam = _scene(rng)
    Km = np.array([[K[0], 0, K[2]], [0, K[1], K[3]], [0, 0, 1.0]])
    cv_px, _ = cv2.projectPoints(cam.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), Km, dist)
    np.testing.assert_allclose(project(cam, K, dist), cv_px.reshape(-1, 2), atol=1e-9)
    pixels = project(cam, K, dist)
    noise = gtsam.noiseModel.Isotropic.Sigma(2 * len(corners), 0.3)
    factor = board_view_factor(0, 1, 2, 3, corners, pixels, dist, noise)
    assert np.abs(whitened_error(factor, _values(B, H, X, K))).max() < 1e-8
    # away from the truth, the analytic Jacobians match central differences
    off = _values(B @ make_pose(Rotation.from_rotvec([0.01, -0.02, 0.01]).as_matrix(), [0.002, 0.001, -0.003]),
                  H, X @ make_pose(t=[0.001, -0.002, 0.001]), K + np.array([3.0, -2.0, 1.5, -1.0]))
    assert max_relative_jacobian_error(factor, off) < 1e-5


def test_distortion_jacobian_and_shape_guards():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.6, 0.6, (20, 2))
    _, J = distort(xy, DIST)
    h = 1e-7
    for k in range(2):
        e = np.zeros(2)
        e[k] = h
        numeric = (distort(xy + e, DIST)[0] - distort(xy - e, DIST)[0]) / (2 * h)
        np.testing.assert_allclose(J[:, :, k], numeric, atol=1e-6)
    corners, *_ = _scene(rng)
    noise = gtsam.noiseModel.Isotropic.Sigma(2 * len(corners), 0.3)
    with pytest.raises(FactorShapeError, match="M×2 pixels"):
        board_view_factor(0, 1, 2, 3, corners, np.zeros((3, 2)), DIST, noise)
    with pytest.raises(FactorShapeError, match="dimension"):
        board_view_factor(0, 1, 2, 3, corners[:4], np.zeros((4, 2)), DIST, noise)
    with pytest.raises(FactorShapeError, match="distortion"):
        board_view_factor(0, 1, 2, 3, corners, np.zeros((len(corners), 2)), np.zeros(6), noise)
