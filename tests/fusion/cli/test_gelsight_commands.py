"""The GelSight commands: `vtloc tactile`, `vtloc calibrate-gelsight` and `vtloc bench tactile-real`."""

import json

import cv2
import numpy as np
import pytest

from vtloc.frontends.core.rig import GelSightConfig
from vtloc.frontends.gelsight.calibration import load_calibration
from vtloc.frontends.gelsight.presses import load_presses
from vtloc.fusion.cli.main import main
from vtloc.sim.world import gelsight as gs


@pytest.fixture(scope="module")
def contact_pair():
    sim = gs.GelSightSimulator(GelSightConfig(), seed=2)
    frame, truth = sim.render_indentation(gs.sphere_indentation((480, 640), (300, 260), 3.0, 0.8, 0.0295), 1)
    return frame.image, sim.background(0).image, truth


def test_tactile_png_and_npy(tmp_path, contact_pair, capsys):
    image, background, truth = contact_pair
    cv2.imwrite(str(tmp_path / "img.png"), image[..., ::-1])        # PNG on disk is BGR
    cv2.imwrite(str(tmp_path / "bg.png"), background[..., ::-1])
    out = tmp_path / "out"
    rc = main(["tactile", str(tmp_path / "img.png"), "--background", str(tmp_path / "bg.png"),
               "--calib", "default", "--out", str(out), "--json", str(tmp_path / "s.json")])
    assert rc == 0
    depth, normals, mask = (np.load(out / f) for f in ("depth_mm.npy", "normals.npy", "mask.npy"))
    assert depth.shape == (480, 640) and normals.shape == (480, 640, 3) and mask.dtype == bool
    assert cv2.imread(str(out / "shaded.png")).shape == (480, 640, 3)
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["valid"] and summary["in_contact"] and summary["contact_area_mm2"] > 1.0
    iou = (mask & truth.mask).sum() / (mask | truth.mask).sum()
    assert iou > 0.7
    # The same image as .npy (RGB) gives the same maps.
    np.save(tmp_path / "img.npy", image)
    np.save(tmp_path / "bg.npy", background)
    rc = main(["tactile", str(tmp_path / "img.npy"), "--background", str(tmp_path / "bg.npy"), "--out",
               str(tmp_path / "out2")])
    assert rc == 0
    assert np.allclose(np.load(tmp_path / "out2" / "depth_mm.npy"), depth, atol=1e-6)


def test_tactile_bad_input(tmp_path, contact_pair, capsys):
    _, background, _ = contact_pair
    assert main(["tactile", str(tmp_path / "missing.png"), "--out", str(tmp_path / "o")]) == 1
    assert "cannot read" in capsys.readouterr().err
    np.save(tmp_path / "bg.npy", background)
    rc = main(["tactile", str(tmp_path / "bg.npy"), "--background", str(tmp_path / "bg.npy"), "--out",
               str(tmp_path / "o"), "--json", "-"])
    assert rc == 0
    out = capsys.readouterr().out
    summary = json.loads(out[out.index("{"):])
    assert not summary["valid"] and "no_contact" in summary["reason"]
    assert not np.load(tmp_path / "o" / "mask.npy").any()


def test_calibrate_gelsight_and_bench(tmp_path, capsys):
    real = load_presses(gs.taxim_calib_dir() / "dataPack.npz", 2.0, 0.0295)
    idx = [0, 12, 24, 36]
    pack = tmp_path / "pack.npz"
    np.savez(pack, f0=real.background[..., ::-1], imgs=real.images[idx][..., ::-1],
             touch_center=real.centers_px[idx], touch_radius=real.radii_px[idx])
    out = tmp_path / "calib.npz"
    rc = main(["calibrate-gelsight", str(pack), "--ball-radius-mm", "2.0", "--pixmm", "0.0295", "--out", str(out),
               "--max-iter", "20"])
    assert rc == 0
    calib = load_calibration(out, expect_shape=(480, 640))
    assert calib.meta["n_presses"] == 4 and calib.lut is not None and calib.mlp is not None
    # A wrong ball radius makes the annotated circles impossible: a clear error, exit code 1.
    rc = main(["calibrate-gelsight", str(pack), "--ball-radius-mm", "1.0", "--pixmm", "0.0295", "--out",
               str(tmp_path / "x.npz")])
    assert rc == 1 and "ball radius" in capsys.readouterr().err
    # The bench on a few presses with the lookup table (the full 4-fold MLP run is `vtloc bench tactile-real`).
    rc = main(["bench", "tactile-real", "--presses", str(pack), "--method", "lut", "--folds", "2",
               "--json", str(tmp_path / "b.json")])
    assert rc == 0
    assert "| lut |" in capsys.readouterr().out
    res = json.loads((tmp_path / "b.json").read_text())
    for key in ("median_normal_deg", "depth_shape_mae_mm", "center_minus_rim_mm", "center_minus_rim_truth_mm"):
        assert np.isfinite(res[key]), key
    assert len(res["methods"]["lut"]["per_press"]) == 4
