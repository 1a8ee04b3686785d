"""Interaction-matrix trajectory correction."""

import numpy as np
import pytest

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.poe.servo_correction import (
    CameraCorrection,
    camera_correction,
    combine,
    interaction_matrix_translation,
    small_angle_correction,
    world_correction,
)

K = np.array([[457.0, 0.0, 319.5], [0.0, 457.0, 239.5], [0.0, 0.0, 1.0]])


def test_matches_small_angle_form_near_the_centre():
    rng = np.random.default_rng(0)
    for _ in range(20):
        poe = K[:2, 2] + rng.uniform(-15, 15, 2)
        goal = poe + rng.uniform(-10, 10, 2)
        Z = rng.uniform(0.2, 1.0)
        d = camera_correction(goal, poe, K, Z)
        small = small_angle_correction(goal, poe, 457.0, Z)
        # second-order terms in the normalized coordinates (≤ 0.06 here) bound the difference
        assert np.allclose(d[:2], small, rtol=0.01, atol=2e-5), (d, small)
        assert abs(d[2]) < 0.1 * np.linalg.norm(small) + 1e-9   # z ≈ (x, y)·Δt, dropped later


def test_correction_scales_with_depth_and_moves_goal_image_onto_poe():
    goal, poe = np.array([350.0, 220.0]), np.array([330.0, 245.0])
    d1 = camera_correction(goal, poe, K, 0.4)
    d2 = camera_correction(goal, poe, K, 0.8)
    assert np.allclose(d2, 2 * d1)
    # first order: the goal's image moves by L_t Δt = −e (normalized), onto the POE
    s = (goal - K[:2, 2]) / 457.0
    L = interaction_matrix_translation(*s, 0.4)
    assert np.allclose(L @ d1, -(goal - poe) / 457.0)


def test_world_rotation_drops_z_and_cameras_combine_by_covariance():
    world_R_cam = np.diag([1.0, -1.0, -1.0])            # a camera looking straight down
    w = world_correction(np.array([0.01, 0.02, 0.03]), world_R_cam)
    assert np.allclose(w, [0.01, -0.02, 0.0])
    a = CameraCorrection("a", np.array([0.01, 0.0, 0.0]), np.eye(2) * 1e-6)
    b = CameraCorrection("b", np.array([0.02, 0.0, 0.0]), np.eye(2) * 4e-6)
    assert np.allclose(combine([a, b]), [0.012, 0.0, 0.0])


def test_bad_values_raise_vtloc_errors():
    with pytest.raises(InputError, match="depth"):
        interaction_matrix_translation(0.0, 0.0, 0.0)
    with pytest.raises(InputError, match="non-finite"):
        camera_correction([np.nan, 1.0], [0.0, 0.0], K, 1.0)
    with pytest.raises(InputError, match="no camera"):
        combine([])
