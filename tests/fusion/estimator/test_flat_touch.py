"""A rank-3 (flat) touch does not move the estimate in the directions it does not observe."""

from dataclasses import replace

import gtsam
import numpy as np

from vtloc.factors.pose3 import to_pose3
from vtloc.frontends.core.poses import inverse, pose_distance_m_rad
from vtloc.frontends.core.rig import load_rig
from vtloc.fusion.estimator.estimator import Estimator
from vtloc.sim.standins.measurements import TouchSpec, feed, make_descent, make_touch
from vtloc.sim.world.cell import recorded_rig

RIG = recorded_rig(load_rig(), None)   # the synthetic measurements come from this exact rig: calibrated to a hair
HAND_T_GEL = RIG.gelsight.hand_T_gel.matrix()
FLAT = TouchSpec(quality="flat")  # drifts 20 mm, -15 mm and 10° of yaw where it is blind


def _gel_T_obj(est, estimate):
    return inverse(est.hand_estimate(-1) @ HAND_T_GEL) @ estimate.world_T_obj


def _fused_with(sc, spec):
    est = Estimator(RIG, mode="fused")
    before = feed(est, sc, touch=False)[-1]
    touch, _ = make_touch(RIG, sc.true_world_T_hand[-1], sc.world_T_obj, sc.robot_states[-1].stamp_ns, spec,
                          np.random.default_rng(5))  # same noise in the observed directions
    decision = est.add_tactile(touch)
    return est, before, est.update(), decision


def test_flat_touch_ignores_its_unobserved_directions():
    """The touch's claims along the blind directions have no effect: a 25 mm / 10° drift there changes nothing."""
    sc = make_descent(RIG, n_states=25, seed=21, touch=None, cam_lateral_sigma_m=1e-3, cam_depth_sigma_m=5e-3)
    est_d, before, drifted, decision = _fused_with(sc, FLAT)
    _, _, clean, _ = _fused_with(sc, replace(FLAT, unobserved_drift=(0.0, 0.0, 0.0, 0.0)))
    assert decision.accepted and decision.rank == 3
    dt, dr = pose_distance_m_rad(drifted.world_T_obj, clean.world_T_obj)
    # only the SE(3) log's second-order coupling leaks (measured ~15 µm for this 25 mm / 10° drift)
    assert dt < 5e-5 and np.degrees(dr) < 0.01
    # in the contact frame, the blind directions (gel yaw, gel x/y) moved only through the vision
    # correlations with the corrected tilts: a fraction of a millimetre, against the 25 mm / 10° drift
    xi = gtsam.Pose3.Logmap(to_pose3(_gel_T_obj(est_d, drifted) @ inverse(_gel_T_obj(est_d, before))))
    assert np.degrees(abs(xi[2])) < 0.1 and np.linalg.norm(xi[3:5]) < 1e-3
    # and it does use what it observes: the gel-normal distance now matches the touch
    true_gel = inverse(sc.true_world_T_hand[-1] @ HAND_T_GEL) @ sc.world_T_obj
    assert abs(_gel_T_obj(est_d, drifted)[2, 3] - true_gel[2, 3]) < 1e-4


def test_sequential_flat_touch_repeats_the_papers_failure():
    sc = make_descent(RIG, n_states=25, seed=21, touch=FLAT, cam_lateral_sigma_m=1e-3, cam_depth_sigma_m=5e-3)
    vision = Estimator(RIG, mode="vision")
    seq = Estimator(RIG, mode="sequential")
    v = feed(vision, sc)[-1]
    s = feed(seq, sc)[-1]
    err_v = pose_distance_m_rad(sc.world_T_obj, v.world_T_obj)[0]
    err_s = pose_distance_m_rad(sc.world_T_obj, s.world_T_obj)[0]
    assert err_v < 3e-3 and err_s > 15e-3
    # its covariance at least admits the unobserved directions: they carry the vision uncertainty
    assert np.sqrt(np.max(np.linalg.eigvalsh(s.cov[3:, 3:]))) > 1e-4


def test_sequential_keeps_its_priors_covariance_where_the_touch_is_blind():
    """Aligned from another visual estimate (the paper's), the blind directions carry that one's covariance."""
    sc = make_descent(RIG, n_states=25, seed=21, touch=FLAT, cam_lateral_sigma_m=1e-3, cam_depth_sigma_m=5e-3)
    own, given = Estimator(RIG, mode="sequential"), Estimator(RIG, mode="sequential")
    feed(own, sc, touch=False)
    feed(given, sc, touch=False)
    prior_cov = np.diag([np.radians(1.0)] * 3 + [0.002, 0.002, 0.005]) ** 2    # the paper method's fixed one
    assert own.add_tactile(sc.touch).accepted and given.add_tactile(sc.touch, prior_cov=prior_cov).accepted
    s_own, s_given = own.update(), given.update()
    np.testing.assert_array_equal(s_own.world_T_obj, s_given.world_T_obj)   # the pose is the touch's alone
    # the blind directions: the given prior's ~mm sigmas, not the estimator's own sharper vision
    widest = [np.sqrt(np.max(np.linalg.eigvalsh(s.cov[3:, 3:]))) for s in (s_own, s_given)]
    assert widest[1] > 1.5e-3 and widest[1] > 1.5 * widest[0], widest   # measured 2.2 mm against 1.1 mm
    # a prior covariance that is not one is refused by name, and nothing is replaced
    bad = Estimator(RIG, mode="sequential")
    feed(bad, sc, touch=False)
    decision = bad.add_tactile(sc.touch, prior_cov=np.full((6, 6), np.nan))
    assert not decision.accepted and "sequential prior covariance" in decision.reason
    assert bad.update().solver != "sequential"
