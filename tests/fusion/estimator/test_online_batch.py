"""Online iSAM2 against batch LM on the same synthetic data, and accuracy against truth."""

import numpy as np
import pytest

from vtloc.frontends.core.poses import pose_distance_m_rad
from vtloc.frontends.core.rig import load_rig
from vtloc.fusion.estimator.estimator import Estimator
from vtloc.sim.standins.measurements import feed, make_descent
from vtloc.sim.world.cell import recorded_rig

RIG = recorded_rig(load_rig(), None)   # the synthetic measurements come from this exact rig: calibrated to a hair


@pytest.mark.parametrize("seed", [1, 3])
def test_fused_isam2_matches_batch(seed):
    sc = make_descent(RIG, n_states=30, seed=seed)
    est = Estimator(RIG, mode="fused")
    online = feed(est, sc)[-1]
    offline = est.batch()
    assert online.solver == "isam2" and offline.solver == "batch"
    dt, dr = pose_distance_m_rad(online.world_T_obj, offline.world_T_obj)
    assert dt < 1e-4 and np.degrees(dr) < 0.05  # the acceptance: 0.1 mm and 0.05°
    np.testing.assert_allclose(online.cov, offline.cov, rtol=0, atol=0.02 * np.abs(offline.cov).max())
    assert online.diagnostics["gating"][0]["accepted"]


def test_vision_final_relinearized_matches_batch_and_truth():
    sc = make_descent(RIG, n_states=30, seed=2)
    est = Estimator(RIG, mode="vision")
    feed(est, sc, touch=False)
    online = est.update(relinearize_all=True)
    offline = est.batch()
    dt, dr = pose_distance_m_rad(online.world_T_obj, offline.world_T_obj)
    assert dt < 1e-4 and np.degrees(dr) < 0.05
    # against truth: the synthetic camera noise is ~0.3 mm / 0.3° per frame, so a few sigma of the marginal
    et, er = pose_distance_m_rad(sc.world_T_obj, online.world_T_obj)
    sigma_t = np.sqrt(np.trace(online.cov[3:, 3:]))
    assert online.constrained
    assert et < 4 * sigma_t and et < 2e-3
    assert np.degrees(er) < 0.5


def test_keyframes_are_decimated_by_travel():
    sc = make_descent(RIG, n_states=30, seed=4, touch=None)
    from dataclasses import replace

    from vtloc.fusion.estimator.config import EstimatorConfig

    travel = np.linalg.norm(sc.robot_states[1].world_T_hand[:3, 3] - sc.robot_states[0].world_T_hand[:3, 3])
    cfg = replace(EstimatorConfig(), keyframe_travel_m=2.5 * travel)
    est = Estimator(RIG, cfg, mode="vision")
    for state in sc.robot_states:
        est.add_robot_state(state)
    assert est.diagnostics["keyframes"] == 10  # every third state: 0, 3, ..., 27


def test_fixed_lag_marginalization_keeps_agreement_with_batch():
    """Older keyframes folded into a linear marginal: O stays, the graph is bounded, batch still agrees."""
    from dataclasses import replace

    from vtloc.fusion.estimator.config import EstimatorConfig

    sc = make_descent(RIG, n_states=40, seed=5)
    cfg = replace(EstimatorConfig(), max_live_keyframes=12, marginalize_chunk=5)
    est = Estimator(RIG, cfg, mode="fused")
    online = feed(est, sc)[-1]
    diag = online.diagnostics
    assert diag["factors"]["marginalized_keyframes"] >= 25 and diag["live_keyframes"] <= 12
    assert diag["gating"][0]["accepted"]
    offline = est.batch()  # all original factors, none marginalized
    dt, dr = pose_distance_m_rad(online.world_T_obj, offline.world_T_obj)
    assert dt < 1e-4 and np.degrees(dr) < 0.05
    # a late measurement for a marginalized keyframe is refused with a reason, not attached wrongly
    assert not est.add_cam_pose(sc.cam_poses[0][0])
    assert "marginalized" in diag_reason(est)


def diag_reason(est):
    return est.diagnostics["skipped"][-1]["reason"]
