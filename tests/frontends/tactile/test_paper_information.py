"""Honest information for the paper's tactile alignment (frontends/tactile/paper_information.py): rank-aware
where the published method claims six directions, never passing a diverged or uncovered pose."""

import numpy as np

from vtloc.frontends.core.rig import GelSightConfig
from vtloc.frontends.tactile.info import local, retract
from vtloc.frontends.tactile.paper import PaperSettings, align_paper
from vtloc.frontends.tactile.paper_information import honest_paper
from vtloc.sim.standins.tactile_patches import make_patch, touch, touching_pose

CFG = GelSightConfig()


def _paper(kind, prior_xi, seed=3, **pose):
    mesh = make_patch(kind, seed=seed)
    T_true = touching_pose(mesh, CFG, press_mm=0.6, **pose)
    maps = touch(mesh, T_true, CFG, rng=np.random.default_rng(seed))
    prior = retract(T_true, np.asarray(prior_xi, dtype=np.float64))
    meas = align_paper(maps.depth_mm, maps.normals, maps.mask, mesh, prior, CFG,
                       settings=PaperSettings(levels=(3, 4), max_iterations=4))
    return mesh, T_true, maps, prior, meas


def test_a_flat_touch_keeps_three_directions_where_the_paper_claims_six():
    mesh, T_true, maps, prior, meas = _paper("flat", [0.0, 0.0, 0.02, 0.002, -0.001, 0.0])
    assert meas.rank == 6                                   # the paper's own claim
    honest = honest_paper(meas, maps.depth_mm, maps.normals, maps.mask, mesh, prior, CFG)
    assert honest.valid and honest.quality == "flat" and honest.rank == 3
    # no information along the plane's shifts nor about its normal (the gel's z axis is the plane's normal)
    for direction in ([0, 0, 1, 0, 0, 0], [0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 1, 0]):
        d = np.asarray(direction, dtype=np.float64)
        d = np.concatenate([T_true[:3, :3].T @ d[:3], T_true[:3, :3].T @ d[3:]])   # gel axes -> object tangent
        assert d @ honest.information @ d < 1e-6 * np.trace(honest.information)
    assert honest.gel_T_obj is meas.gel_T_obj and len(honest.candidates) == 1


def test_a_textured_touch_is_trusted_as_far_as_its_error_allows():
    mesh, T_true, maps, prior, meas = _paper("textured", [0.003, -0.002, 0.01, 0.001, 0.001, 0.0],
                                             rotvec_deg=(1.0, 1.0, 10.0))
    honest = honest_paper(meas, maps.depth_mm, maps.normals, maps.mask, mesh, prior, CFG)
    assert honest.valid and honest.rank >= 5
    e = local(T_true, honest.gel_T_obj)
    assert float(e @ honest.information @ e) < 25.0 * 6     # within a few sigma, as for the improved one
    assert np.all(np.linalg.eigvalsh(honest.information) <= np.linalg.eigvalsh(meas.information).max())


def test_a_diverged_or_uncovered_paper_pose_is_no_measurement_with_the_reason():
    mesh, _, maps, _, meas = _paper("textured", [0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    far_prior = retract(meas.gel_T_obj, np.array([0.0, 0.3, 0.0, 0.0, 0.0, 0.0]))    # 17° away
    diverged = honest_paper(meas, maps.depth_mm, maps.normals, maps.mask, mesh, far_prior, CFG)
    assert not diverged.valid and "diverged" in diverged.reason and diverged.method == "paper"
    off = retract(meas.gel_T_obj, np.array([0.0, 0.0, 0.0, 0.03, 0.0, 0.0]))         # 3 cm off the patch
    moved = type(meas)(**{**vars(meas), "gel_T_obj": off, "candidates": []})
    uncovered = honest_paper(moved, maps.depth_mm, maps.normals, maps.mask, mesh, off, CFG)
    assert not uncovered.valid and ("covers" in uncovered.reason or "mesh" in uncovered.reason)
