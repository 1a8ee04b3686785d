"""Rank-aware tactile information with the reconstruction's systematic floor (frontends.tactile_info)."""

import numpy as np

from vtloc.frontends.tactile_info import observability, tangent_scale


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

    from vtloc.frontends.rig import GelSightConfig
    from vtloc.frontends.tactile_align import systematic_trans_cov

    cfg = GelSightConfig(systematic_trans_mm=0.3, systematic_depth_mm=0.6)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.4, -1.1, 2.0]).as_matrix()
    C_v = systematic_trans_cov(T, cfg)
    # A tangent step v moves the object by R·v in the gel frame: that displacement has the configured spread.
    R = T[:3, :3]
    np.testing.assert_allclose(R @ C_v @ R.T, np.diag([0.3, 0.3, 0.6]) ** 2 * 1e-6, atol=1e-15)
