"""Rank-aware tactile information with the reconstruction's systematic floor (frontends.tactile_info)."""

import numpy as np

from vtloc.frontends.tactile.info import observability, tangent_scale


def _observability(rank: int, seed: int = 0):
    """A whitened scaled normal matrix that observes ``rank`` random directions strongly."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((6, 6)))
    lam = np.zeros(6)
    lam[:rank] = 10.0 ** rng.uniform(6, 9, rank)
    H = Q @ np.diag(lam) @ Q.T
    return observability(H, tangent_scale(3.0))


def test_no_floor_gives_the_plain_information():
    obs = _observability(6)
    np.testing.assert_allclose(obs.information_with_systematic(0.0, np.zeros((3, 3))), obs.information())


def test_floor_caps_a_full_rank_touch():
    obs = _observability(6, seed=1)
    assert obs.rank == 6
    sr, st = np.radians(1.5), 0.3e-3
    info = obs.information_with_systematic(sr, st**2 * np.eye(3))
    # (Λ⁻¹ + C_sys)⁻¹ is never stronger than C_sys⁻¹ in any direction: C_sys⁻¹ − info is PSD.
    cap = np.diag([sr**-2] * 3 + [st**-2] * 3)
    assert np.linalg.eigvalsh(cap - info).min() > -1e-6 * np.abs(cap).max()
    # and it equals the closed form for a full-rank measurement
    expect = np.linalg.inv(np.linalg.inv(obs.information()) + np.diag([sr**2] * 3 + [st**2] * 3))
    np.testing.assert_allclose(info, expect, rtol=1e-6, atol=1e-6)


def test_systematic_turn_pivots_about_the_contact():
    """A systematic turn about a contact 35 mm from the object's origin moves the origin: the covariance
    of a strong full-rank touch is P·C_sys·Pᵀ, whose origin shift across the lever grows by σ_r × lever,
    and one sigma of turn about the contact (the origin moving on its circle) is one sigma, not more."""
    from vtloc.frontends.core.poses import skew
    from vtloc.frontends.tactile.info import local

    obs = _observability(6, seed=3)
    sr, st = np.radians(2.0), 0.3e-3
    pivot = np.array([0.035, 0.0, 0.0])
    cov = np.linalg.inv(obs.information_with_systematic(sr, st**2 * np.eye(3), pivot_m=pivot))
    P = np.eye(6)
    P[3:, :3] = skew(pivot)
    expect = np.linalg.inv(obs.information()) + P @ np.diag([sr**2] * 3 + [st**2] * 3) @ P.T
    np.testing.assert_allclose(cov, expect, rtol=1e-5, atol=1e-12)
    assert np.isclose(np.sqrt(cov[4, 4]), np.hypot(st, sr * 0.035), rtol=1e-3)   # y across the x lever
    turn = np.eye(4)                      # σ_r about z through the pivot
    c, s = np.cos(sr), np.sin(sr)
    turn[:2, :2] = [[c, -s], [s, c]]
    turn[:3, 3] = pivot - turn[:3, :3] @ pivot
    xi = local(np.eye(4), turn)
    assert 0.9 < float(xi @ np.linalg.solve(cov, xi)) < 1.1
    # about the origin instead, the same turn would have claimed (σ_r × lever / σ_t)² ≈ 16 times more
    plain = obs.information_with_systematic(sr, st**2 * np.eye(3))
    assert float(xi @ plain @ xi) > 10.0


def test_floor_keeps_unobserved_directions_at_exactly_zero():
    obs = _observability(3, seed=2)
    assert obs.rank == 3
    info = obs.information_with_systematic(np.radians(1.5), np.diag([0.3e-3, 0.3e-3, 0.6e-3]) ** 2)
    # every unobserved direction: S⁻¹v for v orthogonal to the observed (scaled) basis
    for v in obs.unobserved_basis.T:
        d = v / obs.scale
        assert abs(d @ info @ d) < 1e-9 * np.abs(info).max()
    assert np.linalg.matrix_rank(info, tol=1e-9 * np.abs(info).max()) == 3


def test_systematic_translation_is_anisotropic_in_the_gel_frame():
    from scipy.spatial.transform import Rotation

    from vtloc.frontends.core.rig import GelSightConfig
    from vtloc.frontends.tactile.align import systematic_trans_cov

    cfg = GelSightConfig(systematic_trans_mm=0.3, systematic_depth_mm=0.6)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.4, -1.1, 2.0]).as_matrix()
    C_v = systematic_trans_cov(T, cfg)
    # A tangent step v moves the object by R·v in the gel frame: that displacement has the configured spread.
    R = T[:3, :3]
    np.testing.assert_allclose(R @ C_v @ R.T, np.diag([0.3, 0.3, 0.6]) ** 2 * 1e-6, atol=1e-15)


def _spectrum(lam, seed: int) -> np.ndarray:
    """A scaled normal matrix with eigenvalues ``lam`` along random orthonormal directions."""
    Q, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((6, 6)))
    return Q @ np.diag(lam) @ Q.T


def test_relative_tolerance_drops_only_numerical_noise():
    # 0.25 is 2.5e-10 of the strongest eigenvalue: numerical noise, not present...
    obs = observability(_spectrum([0.0, 0.25, 1e6, 1e7, 1e8, 1e9], 7), tangent_scale(2.0))
    assert obs.rank == 4 and obs.present.sum() == 4
    # ...while a direction at 1e-6 of the strongest, with a std far under the caps, is claimed.
    strong = observability(_spectrum([1e3, 1e6, 1e7, 1e8, 1e9, 1e9], 8), tangent_scale(2.0))
    assert strong.rank == 6


def test_unclaimed_reset_bounds_a_weak_direction_by_its_std():
    # the 0.25 direction present (looser tolerance) but too weak to claim
    obs = observability(_spectrum([0.0, 0.25, 1e6, 1e7, 1e8, 1e9], 9), tangent_scale(2.0), rel_tol=1e-12)
    assert obs.rank == 4 and obs.present.sum() == 5
    S = obs.scale
    null, weak = obs.eigvecs[:, 0], obs.eigvecs[:, 1]
    delta = (7.0 * null + 9.0 * weak + 3.0 * obs.eigvecs[:, 5]) / S
    xi = obs.unclaimed_reset(delta, max_sigmas=1.0)
    c = obs.eigvecs.T @ (S * xi)
    assert abs(c[0] - 7.0) < 1e-9               # a null direction goes all the way back to the prior
    assert abs(c[1] - 2.0) < 1e-6               # a weak one at most 1 σ (σ = 1/√0.25 = 2)
    np.testing.assert_allclose(c[2:], 0.0, atol=1e-9)   # claimed directions stay where the data put them
    small = obs.unclaimed_reset(0.5 * weak / S, max_sigmas=1.0)
    np.testing.assert_allclose(obs.eigvecs.T @ (S * small), [0, 0.5, 0, 0, 0, 0], atol=1e-9)
