"""χ² gating of touches: a 3 mm / 8° wrong touch is rejected, a correct one accepted, candidates selected."""

import numpy as np
import pytest

from vtloc.frontends.core.measurements import Tactile, TactileCandidate
from vtloc.frontends.core.poses import pose_distance_m_rad
from vtloc.frontends.core.rig import load_rig
from vtloc.fusion.estimator.estimator import Estimator
from vtloc.fusion.estimator.gating import chi2_threshold
from vtloc.sim.standins.measurements import TouchSpec, feed, make_descent, make_touch
from vtloc.sim.world.cell import recorded_rig

RIG = recorded_rig(load_rig(), None)   # the synthetic measurements come from this exact rig: calibrated to a hair


def _vision_run(seed=11, mode="fused"):
    sc = make_descent(RIG, n_states=25, seed=seed, touch=None, cam_lateral_sigma_m=1e-3, cam_depth_sigma_m=5e-3,
                      cam_rot_sigma_deg=0.5)
    est = Estimator(RIG, mode=mode)
    before = feed(est, sc, touch=False)[-1]
    return sc, est, before


def _touch(sc, spec, seed=0):
    return make_touch(RIG, sc.true_world_T_hand[-1], sc.world_T_obj, sc.robot_states[-1].stamp_ns, spec,
                      np.random.default_rng(seed))[0]


def test_chi2_thresholds():
    assert chi2_threshold(6, 0.999) == pytest.approx(22.46, abs=0.01)
    assert chi2_threshold(3, 0.999) == pytest.approx(16.27, abs=0.01)


def _contact_frame_error(sc, est, estimate):
    """Error of hand_T_obj at the contact keyframe: where on the object the touch landed."""
    true = np.linalg.inv(sc.true_world_T_hand[-1]) @ sc.world_T_obj
    return pose_distance_m_rad(true, np.linalg.inv(est.hand_estimate(-1)) @ estimate.world_T_obj)


def test_correct_touch_accepted_and_sharpens_contact_frame():
    sc, est, before = _vision_run()
    t_before, _ = _contact_frame_error(sc, est, before)
    decision = est.add_tactile(_touch(sc, TouchSpec()))
    after = est.update()
    assert decision.accepted and decision.rank == 6
    assert 0 <= decision.chi2 < decision.threshold
    t_after, r_after = _contact_frame_error(sc, est, after)
    assert t_after < 1e-4 and np.degrees(r_after) < 0.2  # the touch: 0.02 mm / 0.05° per axis (3σ ≈ 0.15°)
    assert t_after < 0.5 * t_before
    assert after.diagnostics["gating"][0]["accepted"]
    assert after.diagnostics["factors"]["tactile_accepted"] == 1


def test_wrong_touch_rejected_and_removed():
    sc, est, before = _vision_run()
    n_factors = before.diagnostics["active_factors"]
    wrong = _touch(sc, TouchSpec(offset_rot_deg=8.0, offset_trans_m=(0.003, 0.0, 0.0)))
    decision = est.add_tactile(wrong)
    after = est.update()
    assert not decision.accepted and decision.chi2 > decision.threshold
    assert "rejected" in decision.reason
    # the rejected factor left no trace: same factors, and the estimate is the converged vision one
    assert after.diagnostics["active_factors"] == n_factors
    dt, dr = pose_distance_m_rad(est.batch().world_T_obj, after.world_T_obj)
    assert dt < 3e-5 and np.degrees(dr) < 3e-3
    assert pose_distance_m_rad(before.world_T_obj, after.world_T_obj)[0] < 1e-4
    assert after.diagnostics["factors"]["tactile_rejected"] == 1
    assert after.diagnostics["gating"][0]["trials"][0]["passed"] is False


def test_candidate_selection_keeps_the_consistent_one():
    sc, est, _ = _vision_run()
    good = _touch(sc, TouchSpec())
    shifted = _touch(sc, TouchSpec(offset_trans_m=(0.0, 0.002, 0.0)))  # a texture-period alias
    touch = Tactile(good.stamp_ns, shifted.gel_T_obj, good.information, "textured", 20.0, 0.1, "synthetic",
                    candidates=[TactileCandidate(shifted.gel_T_obj, 0.09), TactileCandidate(good.gel_T_obj, 0.1)])
    decision = est.add_tactile(touch)
    assert decision.accepted and decision.chosen == 1
    assert [t.passed for t in decision.trials] == [False, True]


def test_sequential_takes_the_wrong_touch_vision_ignores_it():
    wrong_spec = TouchSpec(offset_rot_deg=8.0, offset_trans_m=(0.003, 0.0, 0.0))
    sc, seq, _ = _vision_run(mode="sequential")
    assert seq.add_tactile(_touch(sc, wrong_spec)).accepted  # the paper's pipeline does not gate
    est_seq = seq.update()
    assert est_seq.solver == "sequential"
    assert pose_distance_m_rad(sc.world_T_obj, est_seq.world_T_obj)[0] > 2e-3
    _, vis, before = _vision_run(mode="vision")
    decision = vis.add_tactile(_touch(sc, wrong_spec))
    assert not decision.accepted and "vision mode" in decision.reason
    assert pose_distance_m_rad(before.world_T_obj, vis.update().world_T_obj)[0] < 5e-5  # iSAM2 settling only
