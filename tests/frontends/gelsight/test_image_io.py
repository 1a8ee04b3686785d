"""GelSight image files: 3-channel 8-bit colour only, under the pixel cap (read from the header, before
decoding), and the size the calibration expects; ``vtloc tactile`` refuses the rest with exit 1 and writes
nothing."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.gelsight.image_io import header_size, read_tactile_image
from vtloc.fusion.cli.main import main

pytestmark = pytest.mark.reliability


def _png(path, array):
    assert cv2.imwrite(str(path), array)
    return path


def test_grayscale_16_bit_and_alpha_images_are_refused(tmp_path):
    with pytest.raises(InputError, match="grayscale"):
        read_tactile_image(_png(tmp_path / "g.png", np.full((48, 64), 128, np.uint8)))
    with pytest.raises(InputError, match="8-bit"):
        read_tactile_image(_png(tmp_path / "w.png", np.full((48, 64, 3), 1000, np.uint16)))
    with pytest.raises(InputError, match="4-channel"):
        read_tactile_image(_png(tmp_path / "a.png", np.full((48, 64, 4), 9, np.uint8)))
    rgb = read_tactile_image(_png(tmp_path / "c.png", np.dstack([np.full((48, 64), v, np.uint8) for v in (1, 2, 3)])))
    assert rgb.shape == (48, 64, 3) and rgb[0, 0].tolist() == [3, 2, 1]        # BGR on disk -> RGB


def test_the_pixel_cap_and_the_expected_size_are_read_from_the_header_first(tmp_path):
    path = _png(tmp_path / "big.png", np.zeros((300, 400, 3), np.uint8))
    assert header_size(path) == (300, 400)
    with pytest.raises(InputError, match="over the cap"):
        read_tactile_image(path, max_pixels=100_000)
    with pytest.raises(InputError, match="is 400x300, but 640x480 is expected"):
        read_tactile_image(path, expect_hw=(480, 640))
    np.save(tmp_path / "big.npy", np.zeros((300, 400, 3), np.uint8))
    assert header_size(tmp_path / "big.npy") == (300, 400)


@pytest.fixture
def pair(tmp_path):
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    return _png(tmp_path / "img.png", image), _png(tmp_path / "bg.png", image // 2)


@pytest.mark.parametrize("bad", ["gray", "small", "background_small", "huge"])
def test_tactile_refuses_bad_images_and_writes_nothing(bad, pair, tmp_path, capsys):
    image, background = pair
    if bad == "gray":
        image = _png(tmp_path / "gray.png", cv2.cvtColor(cv2.imread(str(image)), cv2.COLOR_BGR2GRAY))
    elif bad == "small":
        image = _png(tmp_path / "small.png", np.zeros((240, 320, 3), np.uint8))
    elif bad == "background_small":
        background = _png(tmp_path / "bg_small.png", np.zeros((240, 320, 3), np.uint8))
    else:
        image = _png(tmp_path / "huge.png", np.zeros((8100, 8100), np.uint8))   # 65.6 Mpx: refused unread
    out = tmp_path / "out"
    code = main(["tactile", str(image), "--background", str(background), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 1 and err.startswith("vtloc: error: ") and len(err.strip().splitlines()) == 1, err
    assert not out.exists() or not any(out.iterdir())
