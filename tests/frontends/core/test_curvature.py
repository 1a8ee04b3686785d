"""Honest covariance from a final cost's curvature (frontends/core/curvature.py): the Gauss-Newton form on
a known linear misfit, the Newton step left, inflation of unobserved directions, refusal below the rank."""

import numpy as np
import pytest

from vtloc.frontends.core.curvature import (
    CurvatureSettings,
    curvature_covariance,
    residual_jacobian,
    retract,
)
from vtloc.frontends.core.poses import make_pose, rotvec_to_matrix

LEVER_M = 0.05


def _linear_misfit(rng, n=600, sigma=0.01):
    J = rng.normal(size=(n, 6)) * np.array([1.0, 1.0, 1.0, 30.0, 30.0, 30.0])
    r = rng.normal(0.0, sigma, n)
    r -= J @ np.linalg.lstsq(J, r, rcond=None)[0]        # at the minimum: no step left
    return r, J


def test_at_a_minimum_the_covariance_is_the_scaled_inverse_curvature():
    r, J = _linear_misfit(np.random.default_rng(0))
    st = CurvatureSettings(correlation=4.0, max_std_m=1.0, max_std_deg=90.0)
    res = curvature_covariance(r, J, LEVER_M, st)
    sigma2 = float(r @ r) / (r.size - 6)
    assert res.rank == 6 and not res.inflated and res.reason == ""
    np.testing.assert_allclose(res.cov, 4.0 * sigma2 * np.linalg.inv(J.T @ J), rtol=1e-6, atol=1e-15)
    assert np.linalg.norm(res.newton_step) < 1e-10


def test_a_descent_cut_short_adds_the_step_it_did_not_take():
    r, J = _linear_misfit(np.random.default_rng(1))
    off = np.array([0.0, 0.0, 0.0, 0.002, 0.0, 0.0])    # 2 mm from the minimum along x
    res = curvature_covariance(r + J @ off, J, LEVER_M, CurvatureSettings(max_std_m=1.0, max_std_deg=90.0))
    np.testing.assert_allclose(res.newton_step, -off, atol=1e-9)
    at_min = curvature_covariance(r, J, LEVER_M, CurvatureSettings(max_std_m=1.0, max_std_deg=90.0))
    assert res.cov[3, 3] > at_min.cov[3, 3] + 0.9 * 0.002**2


def test_an_unobserved_direction_is_inflated_not_claimed_and_too_few_are_refused():
    r, J = _linear_misfit(np.random.default_rng(2))
    J[:, 5] = 0.0                                          # nothing responds to a shift along z
    st = CurvatureSettings(max_std_m=1.0, max_std_deg=90.0, inflate_std_m=0.05)
    res = curvature_covariance(r, J, LEVER_M, st)
    assert res.rank == 5 and len(res.inflated) == 1 and "translation" in res.inflated[0]
    assert res.cov[5, 5] == pytest.approx(0.05**2, rel=1e-6)
    assert np.all(np.linalg.eigvalsh(res.cov) > 0)        # full rank, as a camera-pose factor needs
    J[:, 2:] = 0.0
    refused = curvature_covariance(r, J, LEVER_M, st)
    assert refused.cov is None and "only 2 of 6" in refused.reason


def test_a_weakly_observed_direction_beyond_the_caps_is_inflated():
    r, J = _linear_misfit(np.random.default_rng(3))
    J[:, 3] *= 1e-3                                        # x known to about metres: not claimed
    res = curvature_covariance(r, J, LEVER_M, CurvatureSettings(max_std_m=0.02))
    assert res.rank == 5 and res.cov[3, 3] == pytest.approx(0.05**2, rel=1e-3)


def test_the_jacobian_by_central_differences_matches_a_known_pose_misfit():
    T0 = make_pose(rotvec_to_matrix([0.1, -0.2, 0.3]), [0.1, 0.0, 0.4])
    points = np.random.default_rng(4).normal(size=(20, 3)) * 0.05

    def residual(T):   # the points moved by T, against where T0 puts them
        return ((points @ T[:3, :3].T + T[:3, 3]) - (points @ T0[:3, :3].T + T0[:3, 3])).ravel()

    r, J = residual_jacobian(residual, T0, CurvatureSettings())
    assert np.allclose(r, 0.0)
    xi = np.array([1e-4, -2e-4, 1e-4, 1e-5, 2e-5, -1e-5])
    np.testing.assert_allclose(J @ xi, residual(retract(T0, xi)), atol=1e-8)


def test_bad_shapes_and_values_are_refused_by_name():
    r, J = _linear_misfit(np.random.default_rng(5))
    with pytest.raises(ValueError, match="J: expected shape"):
        curvature_covariance(r, J[:, :5], LEVER_M)
    with pytest.raises(ValueError, match="lever_m"):
        curvature_covariance(r, J, -1.0)
    J[0, 0] = np.nan
    assert "not finite" in curvature_covariance(r, J, LEVER_M).reason
