"""Tactile factor: rank-aware whitening, zero error at truth, Jacobians, and the noise-model guards."""

import gtsam
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vtloc.factors.jacobian_check import max_relative_jacobian_error, pose_values, whitened_error
from vtloc.factors.noise import diagonal_sigmas, gaussian_from_covariance, robust
from vtloc.factors.pose3 import to_pose3
from vtloc.factors.tactile import tactile_factor, tactile_whitening
from vtloc.frontends.core.errors import MeasurementError
from vtloc.frontends.core.poses import inverse, make_pose
from vtloc.frontends.core.rig import load_rig

HAND_T_GEL = load_rig().gelsight.hand_T_gel.matrix()


def _random_pose(rng, t_scale=0.5):
    return make_pose(Rotation.from_rotvec(rng.normal(size=3)).as_matrix(), rng.normal(scale=t_scale, size=3))


def _information(rng, rank):
    """Rank-`rank` PSD information with a random (non-diagonal) eigenbasis, sigmas ~0.05 mm / 0.1°."""
    Q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    lam = np.zeros(6)
    lam[:rank] = 1.0 / rng.uniform(5e-5, 2e-3, size=rank) ** 2
    return Q @ np.diag(lam) @ Q.T


@pytest.mark.parametrize("rank", [3, 5, 6])
def test_whitening_reproduces_information(rank):
    rng = np.random.default_rng(10 + rank)
    info = _information(rng, rank)
    wh = tactile_whitening(info)
    assert wh.rank == rank
    np.testing.assert_allclose(wh.information, info, rtol=0, atol=1e-9 * np.abs(info).max())
    assert wh.unobserved.shape == (6, 6 - rank)
    np.testing.assert_allclose(info @ wh.unobserved, 0.0, atol=1e-6 * np.abs(info).max())


def test_whitening_caps_eigenvalues():
    wh = tactile_whitening(np.diag([1e14, 1e6, 1e6, 1e6, 1e6, 1e6]), max_eigenvalue=1e12)
    assert np.linalg.eigvalsh(wh.information).max() == pytest.approx(1e12)


@pytest.mark.parametrize("rank", [3, 6])
def test_zero_at_truth_and_jacobians(rank):
    rng = np.random.default_rng(20 + rank)
    for _ in range(4):
        X, obj = _random_pose(rng), _random_pose(rng)
        gel_T_obj = inverse(X @ HAND_T_GEL) @ obj
        f = tactile_factor(0, 1, HAND_T_GEL, gel_T_obj, tactile_whitening(_information(rng, rank)))
        assert f.dim() == rank
        v = pose_values(X, obj)
        assert np.abs(whitened_error(f, v)).max() < 1e-6  # whitened by up to 2e4 per unit
        w = pose_values(X, obj, rng=rng, scale=0.01)
        assert max_relative_jacobian_error(f, w) < 1e-6


def test_unobserved_direction_has_no_pull():
    rng = np.random.default_rng(30)
    X, obj = _random_pose(rng), _random_pose(rng)
    wh = tactile_whitening(_information(rng, 3))
    f = tactile_factor(0, 1, HAND_T_GEL, inverse(X @ HAND_T_GEL) @ obj, wh)
    v = pose_values(X)
    v.insert(1, to_pose3(obj).retract(1e-3 * wh.unobserved @ np.array([1.0, -2.0, 0.5])))
    # first order zero; the second-order remainder of a 2 mm / 2 mrad step is tiny in whitened units
    assert np.linalg.norm(whitened_error(f, v)) < 0.1


def test_noise_guards():
    with pytest.raises(MeasurementError, match="positive"):
        diagonal_sigmas([0.1, 0.0, 0.1])
    with pytest.raises(MeasurementError, match="not symmetric"):
        gaussian_from_covariance(np.array([[1.0, 0.2], [0.0, 1.0]]))
    with pytest.raises(MeasurementError, match="singular"):
        gaussian_from_covariance(np.array([[1.0, 1.0], [1.0, 1.0]]))
    with pytest.raises(MeasurementError, match="non-finite"):
        gaussian_from_covariance(np.array([[np.nan, 0.0], [0.0, 1.0]]))
    with pytest.raises(MeasurementError, match="observes no direction"):
        tactile_whitening(np.zeros((6, 6)))
    huber = robust(gtsam.noiseModel.Unit.Create(3), "huber", 1.345)
    assert isinstance(huber, gtsam.noiseModel.Robust)
