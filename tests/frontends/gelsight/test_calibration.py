"""GelSight calibration from ball presses: MLP and lookup table, held-out accuracy, files, seeding."""

import itertools

import cv2
import numpy as np
import pytest

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.core.rig import GelSightConfig
from vtloc.frontends.gelsight import mlp as gel_mlp
from vtloc.frontends.gelsight.calibration import (
    DEFAULT_CALIBRATION,
    calibration_for,
    fit_calibration,
    load_calibration,
)
from vtloc.frontends.gelsight.presses import BallPresses, load_presses, sphere_cap
from vtloc.frontends.gelsight.reconstruct import normals_from_slopes
from vtloc.sim.world.gelsight import taxim_calib_dir

TRAIN = np.arange(0, 48, 4)        # 12 presses spread over the pad
TEST = np.array([2, 19, 30, 45])   # disjoint from TRAIN


@pytest.fixture(scope="module")
def presses():
    return load_presses(taxim_calib_dir() / "dataPack.npz", 2.0, 0.0295)


def held_out_median_normal_deg(calib, presses, idx, shrink_px=4):
    angles = []
    for i in idx:
        gx, gy = calib.gradients(presses.images[i], presses.background)
        tx, ty, inside, _ = sphere_cap(presses.shape, presses.centers_px[i], presses.radii_px[i] - shrink_px,
                                       2.0, 0.0295)
        cos = np.sum(normals_from_slopes(gx, gy) * normals_from_slopes(tx, ty), axis=-1)
        angles.append(np.degrees(np.arccos(np.clip(cos, -1, 1)))[inside])
    return float(np.median(np.concatenate(angles)))


def test_mlp_gradient_matches_finite_differences():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(40, 5)).astype(np.float32)
    y = rng.normal(size=(40, 2)).astype(np.float32)
    sizes = [5, 6, 6, 2]
    n = sum(a * b + b for a, b in itertools.pairwise(sizes))
    theta = rng.normal(0, 0.5, n)
    _, grad = gel_mlp._loss_and_grad(theta, x, y, sizes, 1e-3)
    eps = 1e-3
    for k in rng.choice(n, 12, replace=False):
        d = np.zeros(n)
        d[k] = eps
        fd = (gel_mlp._loss_and_grad(theta + d, x, y, sizes, 1e-3)[0]
              - gel_mlp._loss_and_grad(theta - d, x, y, sizes, 1e-3)[0]) / (2 * eps)
        assert abs(fd - grad[k]) < 2e-3 * max(1.0, abs(fd))


def test_mlp_and_lut_generalize_to_held_out_presses(presses, tmp_path):
    """Fitted on 12 presses, tested on 4 others (a quick version of the bench's 4-fold CV)."""
    calib = fit_calibration(presses.subset(TRAIN), method="mlp", max_iter=150, both=True, seed=0)
    mlp_deg = held_out_median_normal_deg(calib, presses, TEST)
    calib.save(tmp_path / "c.npz")
    lut = load_calibration(tmp_path / "c.npz", method="lut")
    lut_deg = held_out_median_normal_deg(lut, presses, TEST)
    print(f"held-out median normal error: MLP {mlp_deg:.2f} deg, LUT {lut_deg:.2f} deg")
    assert mlp_deg < 6.0
    assert lut_deg < 9.0
    # Round trip: the loaded MLP predicts exactly what the fitted one does.
    loaded = load_calibration(tmp_path / "c.npz")
    a = calib.gradients(presses.images[TEST[0]], presses.background)
    b = loaded.gradients(presses.images[TEST[0]], presses.background)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_fit_is_seeded(presses):
    sub = presses.subset([0, 10, 20])
    a = fit_calibration(sub, max_iter=15, seed=7, n_inside=200, n_far=50)
    b = fit_calibration(sub, max_iter=15, seed=7, n_inside=200, n_far=50)
    c = fit_calibration(sub, max_iter=15, seed=8, n_inside=200, n_far=50)
    assert all(np.array_equal(x, y) for x, y in zip(a.mlp.weights, b.mlp.weights))
    assert not np.array_equal(a.mlp.weights[0], c.mlp.weights[0])


def test_background_maps_to_zero_slope():
    calib = load_calibration("default")
    bg = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    for method in ("mlp", "lut"):
        gx, gy = load_calibration("default", method=method).gradients(bg, bg)
        assert np.abs(gx).max() < 1e-6 and np.abs(gy).max() < 1e-6
    assert calib.meta["n_presses"] == 48 and calib.meta["ball_radius_mm"] == 2.0


def test_background_term_warmed_on_a_thread_is_the_one_computed_inline():
    """``warm(in_background=True)`` computes the per-pixel background term on a thread; a reconstruction
    racing it waits for that one result instead of computing a second."""
    rng = np.random.default_rng(1)
    bg = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    img = np.clip(bg.astype(int) + rng.integers(-40, 40, bg.shape), 0, 255).astype(np.uint8)
    inline = load_calibration("default")
    expected = inline.gradients(img, bg)
    warmed = load_calibration("default")
    assert warmed._background_angles is None
    warmed.warm(in_background=True)
    got = warmed.gradients(img, bg)              # may run while the thread still computes
    term = warmed._mlp_background
    for a, b in zip(got, expected):
        np.testing.assert_array_equal(a, b)
    assert warmed._mlp_background is term        # computed once
    np.testing.assert_array_equal(term, inline._mlp_background)


def test_default_calibration_ships_and_wrong_resolution_fails_at_load(tmp_path):
    assert DEFAULT_CALIBRATION.is_file() and DEFAULT_CALIBRATION.stat().st_size < 200_000
    calib = load_calibration("default", expect_shape=(480, 640))
    assert calib.shape == (480, 640) and calib.method == "mlp"
    assert calibration_for(GelSightConfig()).shape == (480, 640)
    with pytest.raises(InputError, match="320x240"):
        calibration_for(GelSightConfig(width=320, height=240))
    with pytest.raises(InputError, match="640x480"):
        load_calibration("default", expect_shape=(240, 320))
    with pytest.raises(InputError):
        calib.gradients(np.zeros((240, 320, 3), np.uint8), np.zeros((240, 320, 3), np.uint8))
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not an npz")
    with pytest.raises(InputError):
        load_calibration(junk)
    other = tmp_path / "other.npz"
    np.savez(other, a=np.zeros(3))
    with pytest.raises(InputError, match="format_version"):
        load_calibration(other)


def test_presses_folder_with_circles_file_and_detection(presses, tmp_path):
    # Write two real presses as PNG (OpenCV writes BGR) with a circles file; one circle is left to detection.
    cv2.imwrite(str(tmp_path / "background.png"), presses.background[..., ::-1])
    for i in (0, 7):
        cv2.imwrite(str(tmp_path / f"p{i}.png"), presses.images[i][..., ::-1])
    c0, r0 = presses.centers_px[0], presses.radii_px[0]
    (tmp_path / "circles.csv").write_text(f"image,col,row,radius_px\np0.png,{c0[0]},{c0[1]},{r0}\np7.png,0,0,0\n")
    loaded = load_presses(tmp_path, 2.0, 0.0295)
    assert len(loaded) == 2
    assert np.array_equal(loaded.images[0], presses.images[0])      # BGR on disk -> RGB in memory
    assert np.array_equal(loaded.background, presses.background)
    # The detected circle lands near the annotation (which is itself good to about ±2–4 px).
    assert np.linalg.norm(loaded.centers_px[1] - presses.centers_px[7]) < 8
    assert abs(loaded.radii_px[1] - presses.radii_px[7]) < 9


def test_implausible_presses_are_refused(presses):
    with pytest.raises(InputError, match="ball radius"):
        BallPresses(presses.images[:2], presses.background, presses.centers_px[:2], presses.radii_px[:2], 1.0, 0.0295)
    with pytest.raises(InputError):
        load_presses(taxim_calib_dir() / "params.json", 2.0, 0.0295)
