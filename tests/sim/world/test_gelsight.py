"""GelSight simulator: the real-data check of the optical model, noise, determinism, meshes."""

import numpy as np
import pytest
import trimesh

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.core.rig import GelSightConfig
from vtloc.frontends.gelsight.presses import load_presses
from vtloc.sim.world import gelsight as gs

R_BALL_MM = 2.0


@pytest.fixture(scope="module")
def presses():
    return load_presses(gs.taxim_calib_dir() / "dataPack.npz", R_BALL_MM, 0.0295)


def ball_press_indentation(presses, i):
    r_mm = presses.radii_px[i] * presses.pixmm
    press = gs.press_depth_for_contact_radius(R_BALL_MM, r_mm)
    return gs.sphere_indentation(presses.shape, presses.centers_px[i], R_BALL_MM, press, presses.pixmm)


def test_real_presses_rerendered_from_geometry(presses):
    """All 48 real presses re-rendered from a 2.00 mm ball: mean |colour error| within 1.2 contact radii
    must be <= 8/255, and well below the background-only baseline."""
    sim = gs.GelSightSimulator(GelSightConfig(), noise_std=0.0)
    v, u = np.mgrid[0:presses.shape[0], 0:presses.shape[1]]
    model, baseline = [], []
    for i in range(len(presses)):
        frame, _ = sim.render_indentation(ball_press_indentation(presses, i), stamp_ns=i)
        c, r = presses.centers_px[i], presses.radii_px[i]
        near = (u - c[0]) ** 2 + (v - c[1]) ** 2 < (1.2 * r) ** 2
        real = presses.images[i].astype(np.float32)
        model.append(np.abs(frame.image.astype(np.float32) - real)[near].mean())
        baseline.append(np.abs(presses.background.astype(np.float32) - real)[near].mean())
    model_err, base_err = float(np.mean(model)), float(np.mean(baseline))
    print(f"real-data check: model {model_err:.2f}/255, background-only {base_err:.2f}/255")
    assert model_err <= 8.0
    assert model_err < 0.5 * base_err


def test_channels_are_rgb_and_swap_would_hurt(presses):
    """The tables are BGR in the files; a red/blue swap must make the re-render clearly worse."""
    optics = gs.load_optical_model()
    # f0 in the file is BGR with mean (B, G, R) ~ (140, 134, 130): in RGB, blue is the brightest channel.
    mean = optics.raw_background.reshape(-1, 3).mean(0)
    assert mean[2] > mean[0]
    i = 0
    ind = ball_press_indentation(presses, i)
    gel = gs.deform_gel(ind, presses.pixmm)
    gx, gy = gs.surface_gradients(gel, presses.pixmm)
    shade = optics.shade(gx, gy)
    real = presses.images[i].astype(np.float32) / 255
    near = ind > 0
    right = np.abs(np.clip(optics.background + shade, 0, 1) - real)[near].mean()
    swapped = np.abs(np.clip(optics.background + shade[..., ::-1], 0, 1) - real)[near].mean()
    assert right < 0.7 * swapped


def test_noise_level_and_determinism():
    sim = gs.GelSightSimulator(GelSightConfig(), seed=3)
    a, b = sim.background(1000), sim.background(1000)
    assert np.array_equal(a.image, b.image)
    c = sim.background(2000)
    assert not np.array_equal(a.image, c.image)
    zero = np.zeros((480, 640), np.float32)
    flat = sim.optics.background + sim.optics.shade(zero, zero)   # the flat gel, noise-free
    resid = a.image.astype(np.float64) / 255 - flat
    inner = resid[20:-20, 20:-20]  # away from any clipping
    assert abs(inner.std() - 7 / 255) < 0.05 * 7 / 255
    other = gs.GelSightSimulator(GelSightConfig(), seed=4).background(1000)
    # A no-contact frame is exactly the flat gel through the same model, so ΔRGB of no contact is noise only.
    flat_frame, truth = sim.render_indentation(zero, 1000)
    assert np.array_equal(flat_frame.image, a.image) and not truth.mask.any()
    assert not np.array_equal(a.image, other.image)


def test_lowpass_turns_a_cliff_into_a_slope():
    """A flat-topped punch: the gel follows the pressed core, but its edge slopes instead of dropping."""
    ind = np.zeros((120, 160), np.float32)
    ind[40:80, 60:100] = 0.5
    gel = gs.deform_gel(ind, 0.0295)
    assert np.allclose(gel[45:75, 65:95], 0.5, atol=1e-6)   # the core is kept exactly
    assert 0.0 < gel[60, 55] < 0.5                              # the gel slopes down outside the punch
    step = np.abs(np.diff(gel[60])).max()
    assert step < 0.5 * 0.5                                     # no cliff left


def test_render_a_mesh_through_the_gel_viewport():
    """A 2 mm ball mesh 0.5 mm past the gel plane: the truth mask is the contact circle."""
    cfg = GelSightConfig()
    sim = gs.GelSightSimulator(cfg, seed=0)
    ball = trimesh.creation.icosphere(subdivisions=5, radius=R_BALL_MM / 1000)
    press_mm = 0.5
    gel_T_obj = np.eye(4)
    gel_T_obj[2, 3] = (cfg.gel_distance_mm + R_BALL_MM - press_mm) / 1000
    frame, truth = sim.render(ball, gel_T_obj, stamp_ns=5)
    a_mm = np.sqrt(R_BALL_MM**2 - (R_BALL_MM - press_mm) ** 2)
    area_px = truth.mask.sum()
    assert abs(area_px * cfg.pixmm**2 / (np.pi * a_mm**2) - 1) < 0.03
    assert abs(truth.depth_mm.max() - press_mm) < 0.01
    assert frame.image.shape == (cfg.height, cfg.width, 3) and frame.image.dtype == np.uint8
    # Normals face the sensor, and tilt outward from the centre.
    assert np.all(truth.normals[..., 2] < 0)
    v, u = np.nonzero(truth.mask)
    right = u > (cfg.width - 1) / 2 + 10
    assert np.all(truth.normals[v[right], u[right], 0] > 0)
    bg = sim.background(5).image.astype(np.float32)
    assert np.abs(frame.image.astype(np.float32) - bg)[truth.mask].mean() > 10


def test_bad_indentation_is_refused():
    sim = gs.GelSightSimulator(GelSightConfig())
    with pytest.raises(InputError):
        sim.render_indentation(np.zeros((10, 10)), 0)
    with pytest.raises(InputError):
        sim.render_indentation(np.full((480, 640), np.nan), 0)
    with pytest.raises(InputError):
        gs.press_depth_for_contact_radius(2.0, 2.5)
