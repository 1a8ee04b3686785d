"""The paper's alignment (Eq. 4): its cost, its descent, and its (deliberately naive) full-rank claim."""

import numpy as np

from vtloc.frontends.core.poses import pose_distance_m_rad
from vtloc.frontends.core.rig import GelSightConfig
from vtloc.frontends.gelsight.view import GelRenderer, GelView, crop_to_view
from vtloc.frontends.tactile.info import retract
from vtloc.frontends.tactile.inputs import at_level, check_touch
from vtloc.frontends.tactile.paper import PaperSettings, align_paper, paper_cost
from vtloc.sim.standins.tactile_patches import make_patch, touch, touching_pose

CFG = GelSightConfig()


def test_paper_cost_is_lowest_at_the_truth_and_descent_reduces_it():
    mesh = make_patch("textured", seed=4)
    T_true = touching_pose(mesh, CFG, press_mm=0.6, rotvec_deg=(1.0, 1.0, 10.0))
    maps = touch(mesh, T_true, CFG, rng=np.random.default_rng(4))
    base, _ = check_touch(maps.depth_mm, maps.normals, maps.mask, CFG)
    levels = (3, 4)
    pyramid = {lv: at_level(base, CFG, lv) for lv in levels}
    renderer = GelRenderer(crop_to_view(mesh, T_true, GelView.from_config(CFG), 5.0))
    c_true = paper_cost(renderer, T_true, pyramid, CFG)
    for xi in ([0.01, 0, 0, 0, 0, 0], [0, 0, 0, 3e-4, 0, 0], [0, 0, 0, 0, 0, 2e-4]):
        assert paper_cost(renderer, retract(T_true, np.array(xi)), pyramid, CFG) > c_true

    prior = retract(T_true, np.array([0.004, -0.003, 0.0, 2e-4, -1e-4, 1e-4]))
    st = PaperSettings(levels=levels, max_iterations=2)
    meas = align_paper(maps.depth_mm, maps.normals, maps.mask, mesh, prior, CFG, settings=st)
    assert meas.method == "paper" and meas.valid
    assert meas.residual < paper_cost(renderer, prior, pyramid, CFG)
    assert pose_distance_m_rad(T_true, meas.gel_T_obj)[0] < pose_distance_m_rad(T_true, prior)[0]
    # The paper states no uncertainty: its measurement claims all six directions.
    assert meas.rank == 6


def test_paper_method_refuses_bad_input_too():
    mesh = make_patch("flat")
    T = touching_pose(mesh, CFG, press_mm=0.5)
    maps = touch(mesh, T, CFG)
    meas = align_paper(maps.depth_mm, maps.normals, np.zeros_like(maps.mask), mesh, T, CFG)
    assert meas.quality == "no_contact" and meas.method == "paper" and "below" in meas.reason
