"""Bad frames give an invalid Heading with a reason, never an exception."""

import numpy as np
import pytest

from vtloc.frontends.poe.improved import estimate_poe_improved
from vtloc.frontends.poe.paper import estimate_poe_paper
from vtloc.sim.standins.poe_flow import noise_texture

K = np.array([[200.0, 0.0, 79.5], [0.0, 200.0, 59.5], [0.0, 0.0, 1.0]])


def rgb(gray):
    return np.repeat(gray[:, :, None], 3, axis=2)


@pytest.fixture(scope="module")
def frame():
    return rgb(noise_texture(256, seed=5)[:120, :160])


@pytest.mark.parametrize(
    "case, expected",
    [("sizes", "sizes differ"), ("black", "blank"), ("still", "no motion"), ("stamps", "does not follow")],
)
def test_invalid_with_reason(frame, case, expected):
    i0, i1, stamps = frame, frame.copy(), (0, 10)
    if case == "sizes":
        i1 = frame[:100, :150].copy()
    elif case == "black":
        i1 = np.zeros_like(frame)
    elif case == "stamps":
        stamps = (10, 10)
    for est in (
        estimate_poe_improved(i0, i1, K, stamp0_ns=stamps[0], stamp1_ns=stamps[1], camera_id="c"),
        estimate_poe_paper(i0, i1, stamp0_ns=stamps[0], stamp1_ns=stamps[1], camera_id="c"),
    ):
        assert not est.valid
        assert expected in est.reason, est.reason
        assert np.all(np.isnan(est.poe_px))


def test_nan_depth_and_bad_types(frame):
    shifted = np.roll(frame, 1, axis=1)
    h = estimate_poe_improved(frame, shifted, K, stamp0_ns=0, stamp1_ns=1, camera_id="c",
                              depth0_m=np.full(frame.shape[:2], np.nan))
    assert not h.valid and "depth" in h.reason
    h = estimate_poe_improved(frame.astype(np.float32), shifted, K, stamp0_ns=0, stamp1_ns=1, camera_id="c")
    assert not h.valid and "uint8" in h.reason
    h = estimate_poe_improved(frame, shifted, np.full((3, 3), np.nan), stamp0_ns=0, stamp1_ns=1, camera_id="c")
    assert not h.valid and "intrinsics" in h.reason
