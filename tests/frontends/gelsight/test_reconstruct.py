"""GelSight reconstruction: sim-to-real agreement, depth scale, contact mask, markers and bad input."""

import numpy as np
import pytest
import trimesh

from vtloc.frontends.core.rig import GelSightConfig
from vtloc.frontends.gelsight.calibration import load_calibration
from vtloc.frontends.gelsight.reconstruct import Reconstruction, reconstruct
from vtloc.sim.world import gelsight as gs

CFG = GelSightConfig()


@pytest.fixture(scope="module")
def sim():
    return gs.GelSightSimulator(CFG, seed=11)


@pytest.fixture(scope="module")
def calib():
    return load_calibration("default")


def normal_error_deg(rec, truth):
    cos = np.clip(np.sum(rec.normals * truth.normals, axis=-1), -1.0, 1.0)
    return np.degrees(np.arccos(cos))[truth.mask]


def bumpy_punch():
    """A flat-topped 9 × 6 mm punch with 0.05 mm egg-crate relief (1 mm period), pressed 0.6 mm."""
    v, u = np.mgrid[0:CFG.height, 0:CFG.width]
    x, y = u * CFG.pixmm, v * CFG.pixmm
    top = 0.6 + 0.05 * np.sin(2 * np.pi * x) * np.sin(2 * np.pi * y)
    return np.where((abs(u - 320) < 150) & (abs(v - 240) < 100), top, 0.0).astype(np.float32)


def test_sim_to_real_normals(sim, calib):
    """The calibration fitted on the real presses recovers simulated normals within 8 deg (median), on a
    ball unlike the calibration ball, a mesh ball and a textured punch; depth scale and mask agree too."""
    bg = sim.background(0).image
    ball_mesh = trimesh.creation.icosphere(subdivisions=5, radius=0.003)
    gel_T_obj = np.eye(4)
    gel_T_obj[:3, 3] = [0.002, -0.001, (CFG.gel_distance_mm + 3.0 - 0.8) / 1000]
    cases = {
        "ball 3 mm (mesh)": sim.render(ball_mesh, gel_T_obj, 1),
        "ball 6 mm": sim.render_indentation(gs.sphere_indentation(bg.shape[:2], (250, 300), 6.0, 0.5, CFG.pixmm), 2),
        "textured punch": sim.render_indentation(bumpy_punch(), 3),
    }
    for name, (frame, truth) in cases.items():
        rec = reconstruct(frame.image, bg, calib, CFG.pixmm)
        assert rec.valid and rec.in_contact, name
        med = float(np.median(normal_error_deg(rec, truth)))
        peak_rel = float(rec.depth_mm.max() / truth.depth_mm.max())
        iou = (rec.mask & truth.mask).sum() / (rec.mask | truth.mask).sum()
        print(f"{name}: median normal error {med:.2f} deg, peak depth ratio {peak_rel:.2f}, mask IoU {iou:.2f}")
        assert med <= 8.0, name
        assert 0.75 < peak_rel < 1.25, name
        assert iou > 0.7, name


def test_dst_and_dct_agree(sim, calib):
    frame, truth = sim.render_indentation(gs.sphere_indentation((480, 640), (320, 240), 3.0, 0.8, CFG.pixmm), 4)
    bg = sim.background(0).image
    a = reconstruct(frame.image, bg, calib, CFG.pixmm, method="dst")
    b = reconstruct(frame.image, bg, calib, CFG.pixmm, method="dct")
    m = truth.mask
    shape_a = a.depth_mm[m] - a.depth_mm[m].mean()
    shape_b = b.depth_mm[m] - b.depth_mm[m].mean()
    assert np.abs(shape_a - shape_b).mean() < 0.02


def test_markers_are_masked_and_filled(sim, calib):
    frame, truth = sim.render_indentation(gs.sphere_indentation((480, 640), (320, 240), 3.0, 0.8, CFG.pixmm), 5)
    bg = sim.background(0).image.copy()
    img = frame.image.copy()
    import cv2

    for v in range(20, 480, 40):                       # a marker grid, dark dots of 3 px radius
        for u in range(20, 640, 40):
            cv2.circle(img, (u, v), 3, (30, 30, 30), -1)
            cv2.circle(bg, (u, v), 3, (30, 30, 30), -1)
    plain = reconstruct(img, bg, calib, CFG.pixmm)
    handled = reconstruct(img, bg, calib, CFG.pixmm, markers=True)
    assert handled.marker_mask is not None
    assert handled.marker_mask[20, 20] and not handled.marker_mask[40, 40]
    e_plain = np.mean(normal_error_deg(plain, truth))
    e_handled = np.mean(normal_error_deg(handled, truth))
    assert e_handled < e_plain
    assert np.median(normal_error_deg(handled, truth)) < 8.0


def _assert_invalid(rec: Reconstruction, *words):
    assert not rec.valid and not rec.in_contact and not rec.mask.any()
    assert np.all(rec.depth_mm == 0)
    for w in words:
        assert w in rec.reason, rec.reason


def test_bad_input_gives_an_invalid_result_with_a_reason(sim, calib):
    bg = sim.background(0).image
    _assert_invalid(reconstruct(bg, bg, calib, CFG.pixmm), "no_contact", "identical")
    noisy = sim.background(99).image  # another noise draw: still no contact
    rec = reconstruct(noisy, bg, calib, CFG.pixmm)
    assert not rec.valid and "no_contact" in rec.reason
    _assert_invalid(reconstruct(np.full_like(bg, 255), bg, calib, CFG.pixmm), "saturated")
    small = bg[:240, :320]
    _assert_invalid(reconstruct(small, small, calib, CFG.pixmm), "frame size", "320x240")
    _assert_invalid(reconstruct(bg, bg[:, :600], calib, CFG.pixmm), "background")
    _assert_invalid(reconstruct(bg.astype(np.float32), bg, calib, CFG.pixmm), "uint8")


def test_contact_mask_ignores_a_spike_and_fills_holes():
    from vtloc.frontends.gelsight.reconstruct import contact_mask

    v, u = np.mgrid[0:200, 0:300]
    disc = (u - 150) ** 2 + (v - 100) ** 2 < 40**2
    depth = np.where(disc, 0.5, 0.0).astype(np.float32)
    depth[100, 150] = 0.0              # a one-pixel hole
    depth[10:12, 10:12] = 10.0         # a 2 px spike, e.g. from an extrapolated slope
    mask = contact_mask(depth)
    assert np.array_equal(mask, disc)


def test_slopes_stay_bounded_on_nonsense_colours(calib):
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    bg = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    gx, gy = calib.gradients(img, bg)
    assert np.all(np.isfinite(gx)) and max(np.abs(gx).max(), np.abs(gy).max()) <= np.tan(np.deg2rad(75)) + 1e-4
