"""POE frontends on exact planar homography sequences with known R and t."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vtloc.frontends.core.poses import look_at
from vtloc.frontends.poe.improved import estimate_poe_improved, pair_motion
from vtloc.frontends.poe.paper import (
    AngleHistograms,
    PaperPOEConfig,
    estimate_poe_paper,
    fit_paraboloid,
    uniformity,
    uniformity_from_counts,
)
from vtloc.sim.standins.poe_flow import PlanarScene, relative_rotation, true_poe_px

K = np.array([[457.0, 0.0, 319.5], [0.0, 457.0, 239.5], [0.0, 0.0, 1.0]])
W, H = 640, 480


@pytest.fixture(scope="module")
def scene():
    return PlanarScene.seeded(3, size_px=2048, extent_m=1.5)


def jittered_pair(rng, play_deg, height_m=0.5, step=(0.003, -0.002, -0.03)):
    """Two down-looking camera poses: a known translation ``step`` and per-frame rotation jitter."""
    w0 = look_at([0.02, -0.01, height_m], [0.0, 0.0, 0.0], up=(0, 1, 0))
    w1 = w0.copy()
    w1[:3, 3] += np.asarray(step)
    for w in (w0, w1):
        w[:3, :3] = w[:3, :3] @ Rotation.from_rotvec(rng.normal(0, np.radians(play_deg), 3)).as_matrix()
    return w0, w1


def test_derotated_poe_within_one_px_of_truth(scene):
    rng = np.random.default_rng(0)
    for _ in range(3):
        w0, w1 = jittered_pair(rng, play_deg=0.3)
        i0, i1 = scene.render(K, w0, W, H), scene.render(K, w1, W, H)
        truth = true_poe_px(K, w0, w1)
        normal = w0[:3, :3].T @ [0.0, 0.0, 1.0]
        h = estimate_poe_improved(i0, i1, K, stamp0_ns=0, stamp1_ns=1, camera_id="rgbd", table_normal_cam0=normal)
        assert h.valid and h.method == "improved"
        assert np.linalg.norm(h.poe_px - truth) < 1.0, (h.poe_px, truth)
        # the rotation recovered from the homography is the true one to a few thousandths of a degree
        m = pair_motion(i0, i1, K, table_normal_cam0=normal)
        dR = Rotation.from_matrix(m.cam1_R_cam0 @ relative_rotation(w0, w1).T).magnitude()
        assert np.degrees(dR) < 0.01
        # with the true rotation supplied, the intersection alone is as good
        s = pair_motion(i0, i1, K, cam1_R_cam0=relative_rotation(w0, w1))
        assert np.linalg.norm(s.poe_px - truth) < 1.0


def test_paper_estimator_within_its_expected_spread(scene):
    """Without rotation, Algorithm 1 finds the POE to a few px; with 0.3° jitter it falls apart."""
    rng = np.random.default_rng(1)
    cfg = PaperPOEConfig()
    clean, jittered = [], []
    for _ in range(3):
        w0, w1 = jittered_pair(rng, 0.0, height_m=0.8, step=(0.0005, 0.0, -0.0033))
        h = estimate_poe_paper(scene.render(K, w0, W, H), scene.render(K, w1, W, H), stamp0_ns=0, stamp1_ns=1,
                               camera_id="rgbd", config=cfg)
        assert h.valid and h.method == "paper"
        clean.append(np.linalg.norm(h.poe_px - true_poe_px(K, w0, w1)))
        w0, w1 = jittered_pair(rng, 0.3, height_m=0.8, step=(0.0005, 0.0, -0.0033))
        h = estimate_poe_paper(scene.render(K, w0, W, H), scene.render(K, w1, W, H), stamp0_ns=0, stamp1_ns=1,
                               camera_id="rgbd", config=cfg)
        jittered.append(np.linalg.norm(h.poe_px - true_poe_px(K, w0, w1)) if h.valid else np.inf)
    assert max(clean) < 6.0, clean
    assert np.median(jittered) > 20.0, jittered     # rotation, not the fit, limits the paper's POE


def test_paraboloid_minimum_and_uniformity():
    ys, xs = np.mgrid[0:40, 0:50]
    bowl = 0.01 * (xs - 31.0) ** 2 + 0.02 * (ys - 12.0) ** 2 + 0.3
    rms, px = fit_paraboloid(bowl, 100, 200)
    assert rms < 1e-9 and np.allclose(px, [131.0, 212.0], atol=1e-6)
    assert fit_paraboloid(-bowl, 0, 0) is None                      # a cap has no minimum
    rng = np.random.default_rng(0)
    assert uniformity(rng.uniform(-np.pi, np.pi, 5000), 8) > 0.99
    assert uniformity(np.full(100, 0.3), 8) == pytest.approx(0.0)
    # the integral-image histograms agree with direct ones on any box, clipped at the border
    theta = rng.uniform(-np.pi, np.pi, (50, 60))
    counted = rng.random((50, 60)) > 0.3
    hists = AngleHistograms(theta, counted, 8)
    for u0, v0, u1, v1 in [(0, 0, 20, 20), (10, 5, 60, 50), (55, 45, 70, 70)]:
        direct = uniformity(theta[v0:v1, u0:u1][counted[v0:v1, u0:u1]], 8)
        assert uniformity_from_counts(hists.box(u0, v0, u1, v1)) == pytest.approx(direct)


def test_known_normal_projection_jacobian_matches_finite_differences():
    """The homography refit's analytic Jacobian (R → exp(δθ) R, u → u + δu) against central differences."""
    from vtloc.frontends.poe.improved import known_normal_projection

    rng = np.random.default_rng(4)
    p0 = rng.uniform([0, 0], [W, H], size=(50, 2))
    x0 = np.column_stack([p0, np.ones(len(p0))]) @ np.linalg.inv(K).T
    n = np.array([0.05, -0.1, 1.0]) / np.linalg.norm([0.05, -0.1, 1.0])
    R = Rotation.from_rotvec(rng.normal(0, 0.01, 3)).as_matrix()
    u = np.array([0.01, -0.02, -0.06])
    pix, J = known_normal_projection(x0, K, n, R, u)
    assert J.shape == (2 * len(p0), 6)
    h = 1e-6
    J_num = np.empty_like(J)
    for k in range(6):
        d = np.zeros(6)
        d[k] = h
        plus = known_normal_projection(x0, K, n, Rotation.from_rotvec(d[:3]).as_matrix() @ R, u + d[3:])[0]
        minus = known_normal_projection(x0, K, n, Rotation.from_rotvec(-d[:3]).as_matrix() @ R, u - d[3:])[0]
        J_num[:, k] = (plus - minus) / (2 * h)
    np.testing.assert_allclose(J, J_num, rtol=1e-6, atol=1e-6 * np.abs(J_num).max())
    # and the pixels are the homography's
    Hm = K @ (R + np.outer(u, n)) @ np.linalg.inv(K)
    ph = np.column_stack([p0, np.ones(len(p0))]) @ Hm.T
    np.testing.assert_allclose(pix.reshape(-1, 2), ph[:, :2] / ph[:, 2:3], atol=1e-9)


def test_the_papers_poe_carries_the_rotation_it_does_not_remove():
    from vtloc.frontends.core.measurements import Heading
    from vtloc.frontends.poe.paper import with_rotation_noise

    h = Heading(0, 10, "rgbd", np.array([320.0, 240.0]), 24.0**2 * np.eye(2), True, "paper")
    # a 0.35° jitter over 10 cm at 0.5 m: f·σ·Z/Δz = 600 · 0.0061 · 5 ≈ 18 px added on both axes
    out = with_rotation_noise(h, 600.0, 0.5, 0.10, np.radians(0.35), (640, 480))
    sigma_px = 600.0 * np.radians(0.35) * 0.5 / 0.10
    np.testing.assert_allclose(out.cov_px2, (24.0**2 + sigma_px**2) * np.eye(2))
    assert out.valid and out.method == "paper" and np.array_equal(out.poe_px, h.poe_px)
    # over 2 mm the same jitter could put it anywhere: no heading, and the reason says why
    lost = with_rotation_noise(h, 600.0, 0.5, 0.002, np.radians(0.35), (640, 480))
    assert not lost.valid and "diagonal" in lost.reason
    assert not with_rotation_noise(h, 600.0, 0.5, -0.01, 0.01, (640, 480)).valid   # moving away: no approach
