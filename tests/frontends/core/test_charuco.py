"""The ChArUco board spec: parsing, refusals that name the cause, geometry and the printed image."""

import cv2
import numpy as np
import pytest

from vtloc.frontends.core.charuco import BoardSpec
from vtloc.frontends.core.errors import ConfigError


def test_parse_and_geometry():
    b = BoardSpec.parse("charuco:9x7,30,22,4x4_50")          # DICT_ may be left out, any case
    assert (b.cols, b.rows, b.square_mm, b.marker_mm, b.dictionary) == (9, 7, 30.0, 22.0, "DICT_4X4_50")
    assert str(b) == "charuco:9x7,30,22,DICT_4X4_50" and BoardSpec.parse(str(b)) == b
    assert b.size_m == pytest.approx((0.27, 0.21))
    corners = b.corners_m()
    assert corners.shape == (8 * 6, 3) and np.all(corners[:, 2] == 0)
    np.testing.assert_allclose(corners[0], [0.03, 0.03, 0.0])
    np.testing.assert_allclose(corners.max(axis=0)[:2], [0.24, 0.18])


def test_the_printed_image_is_detected_whole():
    b = BoardSpec.parse("charuco:5x4,40,30,DICT_4X4_50")
    img = b.image(60)
    assert img.shape == (4 * 60, 5 * 60) and img.dtype == np.uint8
    padded = cv2.copyMakeBorder(img, 30, 30, 30, 30, cv2.BORDER_CONSTANT, value=255)
    _corners, ids, _m, _mi = cv2.aruco.CharucoDetector(b.cv_board()).detectBoard(padded)
    assert ids is not None and sorted(ids.ravel().tolist()) == list(range(4 * 3))


@pytest.mark.parametrize("text, match", [
    ("charuco:9x7,30,22,DICT_FOO", "unknown ArUco dictionary 'DICT_FOO'"),
    ("charuco:9x7,30", "expected charuco:COLSxROWS"),
    ("aruco:9x7,30,22,DICT_4X4_50", "expected charuco:COLSxROWS"),
    ("charuco:9x7,30,30,DICT_4X4_50", "must be smaller than the square"),
    ("charuco:2x7,30,22,DICT_4X4_50", "at least 3x3"),
    ("charuco:20x20,30,22,DICT_4X4_50", "need 200 markers, dictionary DICT_4X4_50 has 50"),
])
def test_bad_specs_name_the_cause(text, match):
    with pytest.raises(ConfigError, match=match):
        BoardSpec.parse(text)


def test_an_unknown_dictionary_lists_the_known_ones():
    with pytest.raises(ConfigError) as err:
        BoardSpec.parse("charuco:9x7,30,22,DICT_9X9_50")
    assert "DICT_4X4_50" in str(err.value) and "DICT_APRILTAG_36H11" in str(err.value)
