"""Improved tactile alignment: recovery, rank-aware information, flat patches, repetitive candidates, bad input."""

import numpy as np
import pytest

from vtloc.frontends.core.poses import pose_distance_m_rad
from vtloc.frontends.core.rig import GelSightConfig
from vtloc.frontends.tactile.align import align
from vtloc.frontends.tactile.info import local, retract
from vtloc.sim.standins.tactile_patches import TEETH_PERIOD_MM, make_patch, touch, touching_pose

CFG = GelSightConfig()


def _pose_offset(T, rot_deg, trans_mm):
    """T · Exp(ξ) with the given rotation vector (deg) and translation (mm), in the obj frame."""
    return retract(T, np.concatenate([np.radians(rot_deg), np.asarray(trans_mm) / 1000.0]))


def _touch(kind, seed=0, **pose):
    mesh = make_patch(kind, seed=seed)
    T = touching_pose(mesh, CFG, **pose)
    return mesh, T, touch(mesh, T, CFG, rng=np.random.default_rng(seed))


@pytest.fixture(scope="module")
def textured():
    return _touch("textured", seed=2, press_mm=0.6, rotvec_deg=(2.0, -3.0, 20.0), offset_mm=(1.0, -1.5))


def test_textured_patch_recovers_from_a_vision_level_prior(textured):
    mesh, T_true, maps = textured
    prior = _pose_offset(T_true, (1.5, -1.0, 1.8), (3.0, -2.5, 1.0))   # ~4 mm and ~2.5° off
    meas = align(maps.depth_mm, maps.normals, maps.mask, mesh, prior, CFG, stamp_ns=7)
    assert meas.valid and meas.method == "improved" and meas.stamp_ns == 7
    dt, dr = pose_distance_m_rad(T_true, meas.gel_T_obj)
    assert dt * 1000 < 0.2 and np.degrees(dr) < 0.3
    assert meas.quality == "textured" and meas.rank == 6
    assert meas.contact_area_mm2 > 5.0 and meas.residual < 0.02
    # The claimed precision is honest: the error is within a few sigma of the information.
    e = local(T_true, meas.gel_T_obj)
    assert float(e @ meas.information @ e) < 6 * 25.0


def _unit_info_along(info, direction):
    d = np.asarray(direction, dtype=np.float64)
    return float(d @ info @ d)


def test_flat_patch_has_rank_three_and_stays_put_where_it_cannot_see():
    mesh, T_true, maps = _touch("flat", press_mm=0.5, rotvec_deg=(1.0, 2.0, 30.0))
    prior = _pose_offset(T_true, (1.5, -1.2, 2.0), (3.0, -2.0, 0.8))
    meas = align(maps.depth_mm, maps.normals, maps.mask, mesh, prior, CFG)
    assert meas.quality == "flat" and meas.rank == 3
    e_est, e_prior = local(T_true, meas.gel_T_obj), local(T_true, prior)
    # Observed: the distance along the normal (obj z) and the two tilts.
    assert abs(e_est[5]) * 1000 < 0.1
    assert np.degrees(np.hypot(e_est[0], e_est[1])) < 0.3
    # Unobserved: the turn about the normal and the in-plane shift keep the prior's error, no more.
    assert abs(e_est[2]) <= abs(e_prior[2]) + 1e-5
    assert np.hypot(e_est[3], e_est[4]) <= np.hypot(e_prior[3], e_prior[4]) + 1e-6
    assert np.allclose(e_est[2:5], e_prior[2:5], atol=2e-5)
    # Zero information there, not tiny-but-confident.
    info = meas.information
    for k in (2, 3, 4):
        e = np.zeros(6)
        e[k] = 1.0
        assert _unit_info_along(info, e) < 1e-9 * np.abs(info).max()
    assert min(info[0, 0], info[1, 1], info[5, 5]) > 0


def test_ridge_has_rank_five_with_no_information_along_it():
    mesh, T_true, maps = _touch("ridge", press_mm=0.6, rotvec_deg=(1.0, -1.0, 15.0))
    prior = _pose_offset(T_true, (0.5, 0.5, 1.0), (0.4, 2.0, 0.3))
    meas = align(maps.depth_mm, maps.normals, maps.mask, mesh, prior, CFG)
    assert meas.quality == "ridge" and meas.rank == 5
    along = np.array([0, 0, 0, 0, 1.0, 0])   # the ridge runs along obj y
    assert _unit_info_along(meas.information, along) < 1e-9 * np.abs(meas.information).max()
    e_est, e_prior = local(T_true, meas.gel_T_obj), local(T_true, prior)
    assert abs(e_est[4]) <= abs(e_prior[4]) + 1e-6          # along the ridge: the prior's error
    assert abs(e_est[3]) * 1000 < 0.1                        # across it: measured


@pytest.mark.parametrize("seed", [0, 1])
def test_repetitive_texture_keeps_the_truth_among_its_candidates(seed):
    rng = np.random.default_rng(seed)
    mesh, T_true, maps = _touch("teeth", seed=seed, press_mm=0.6, rotvec_deg=(1.0, -1.0, 5.0),
                                offset_mm=rng.uniform(-2, 2, 2))
    shift = rng.uniform(0.4, 1.0) * TEETH_PERIOD_MM * rng.choice([-1, 1])
    prior = _pose_offset(T_true, (0.5, -0.8, 1.0), (shift, 0.3, 0.2))
    meas = align(maps.depth_mm, maps.normals, maps.mask, mesh, prior, CFG)
    assert meas.valid and len(meas.candidates) >= 2
    errs = [pose_distance_m_rad(T_true, c.gel_T_obj) for c in meas.candidates]
    assert any(t * 1000 < 1.0 and np.degrees(r) < 1.0 for t, r in errs)
    # The alternatives are the texture's period apart, not arbitrary.
    offsets = sorted(t * 1000 for t, _ in errs)
    assert any(abs(o - TEETH_PERIOD_MM) < 0.2 for o in offsets)
    assert meas.gel_T_obj is meas.candidates[0].gel_T_obj or np.allclose(meas.gel_T_obj,
                                                                          meas.candidates[0].gel_T_obj)


def test_bad_input_gives_no_contact_with_a_reason(textured):
    mesh, T_true, maps = textured
    H, W = CFG.height, CFG.width
    cases = {
        "expected shape": (maps.depth_mm[:-1], maps.normals, maps.mask, T_true),
        "below": (maps.depth_mm, maps.normals, np.zeros((H, W), bool), T_true),
        "non-finite": (np.where(maps.mask, np.nan, maps.depth_mm), maps.normals, maps.mask, T_true),
        "away from the sensor": (maps.depth_mm, -maps.normals, maps.mask, T_true),
        "prior_gel_T_obj": (maps.depth_mm, maps.normals, maps.mask, np.full((4, 4), np.nan)),
        "not under the contact": (maps.depth_mm, maps.normals, maps.mask, _pose_offset(T_true, (0, 0, 0),
                                                                                   (60.0, 0, 0))),
    }
    for needle, (d, n, m, prior) in cases.items():
        meas = align(d, n, m, mesh, prior, CFG)
        assert meas.quality == "no_contact" and not meas.valid and meas.rank == 0, needle
        assert needle in meas.reason, (needle, meas.reason)
