"""Self-calibration: with the rig's mounts off by a calibration error, vision is biased; the estimator that
carries the mounts as variables still takes the correct touch and lands near the truth, the one that
trusts the rig rejects it. A probe of the gate keeps nothing."""

import dataclasses

import numpy as np

from vtloc.frontends.core.calibration_uncertainty import CalibrationUncertainty, CameraUncertainty, GelSightUncertainty
from vtloc.frontends.core.poses import make_pose, pose_distance_m_rad
from vtloc.frontends.core.rig import load_rig
from vtloc.fusion.estimator.config import EstimatorConfig
from vtloc.fusion.estimator.estimator import Estimator
from vtloc.fusion.pipeline.touch import wrong_touches
from vtloc.sim.standins.measurements import feed, make_descent
from vtloc.sim.world.cell import CellConfig, MountErrorConfig, draw_cell_errors, recorded_rig

CLAIMED = CalibrationUncertainty(
    cameras={name: CameraUncertainty(latency_ms=0.0, latency_sigma_ms=1.0, hand_T_cam_sigma_mm=1.2,
                                     hand_T_cam_sigma_deg=0.3) for name in ("rgbd", "wide")},
    gelsight=GelSightUncertainty(hand_T_gel_sigma_mm=0.05, hand_T_gel_sigma_deg=0.02), kinematics_sigma_mm=0.05)


def _cell(seed=4):
    nominal = recorded_rig(load_rig(), CLAIMED)
    true = draw_cell_errors(CellConfig(hand_eye=MountErrorConfig(2.0, 0.5)), nominal, seed=seed).true_rig
    return nominal, make_descent(true, n_states=30, seed=seed)   # the measurements come from the true mounts


def _run(nominal, sc, self_calibration: bool, mode: str = "fused"):
    cfg = dataclasses.replace(EstimatorConfig(), self_calibration=self_calibration)
    est = Estimator(nominal, cfg, mode=mode)
    estimates = feed(est, sc)
    return est, estimates[-1]


def test_a_correct_touch_is_taken_although_vision_is_biased_by_the_hand_eye_error():
    nominal, sc = _cell()
    fixed, fixed_final = _run(nominal, sc, self_calibration=False)
    calibrated, final = _run(nominal, sc, self_calibration=True)
    assert not fixed.diagnostics["gating"][0]["accepted"]            # trusting the rig: vision vs touch conflict
    assert calibrated.diagnostics["gating"][0]["accepted"]           # the mounts can give way: the touch fits
    err_fixed = pose_distance_m_rad(sc.world_T_obj, fixed_final.world_T_obj)[0]
    err = pose_distance_m_rad(sc.world_T_obj, final.world_T_obj)[0]
    assert err < 0.5e-3 and err < 0.5 * err_fixed, (err, err_fixed)
    report = calibrated.calibration()
    assert set(report["cameras"]) == {"rgbd", "wide"} and "gelsight" in report
    assert all(len(c["sigma_mm"]) == 3 and c["latency_sigma_ms"] > 0 for c in report["cameras"].values())


def test_the_vision_covariance_carries_the_calibrations_uncertainty():
    nominal, sc = _cell()
    _, fixed = _run(nominal, sc, self_calibration=False, mode="vision")
    _, calibrated = _run(nominal, sc, self_calibration=True, mode="vision")
    sigma_fixed = np.sqrt(np.diag(fixed.cov)[3:])
    sigma = np.sqrt(np.diag(calibrated.cov)[3:])
    assert np.all(sigma > 2.0 * sigma_fixed)                        # no longer claims a fraction of its error
    R = calibrated.world_T_obj[:3, :3]
    err = np.abs(R.T @ (sc.world_T_obj[:3, 3] - calibrated.world_T_obj[:3, 3]))   # in O's tangent
    assert np.all(err < 4 * sigma + 1e-4)


def test_a_probe_of_the_gate_keeps_nothing():
    nominal, sc = _cell()
    est = Estimator(nominal, mode="fused")
    feed(est, sc, touch=False)
    before = est.diagnostics
    touch = sc.touch
    wrong = wrong_touches(touch)["off_3mm_8deg"]
    probe = est.probe_tactile(wrong)
    assert not probe.accepted
    assert est.diagnostics["active_factors"] == before["active_factors"] and est.diagnostics["gating"] == []
    moved = dataclasses.replace(touch, gel_T_obj=make_pose(np.eye(3), (0.0015, 0.0, 0.0)) @ touch.gel_T_obj)
    assert wrong_touches(touch)["tooth_1.5mm"].gel_T_obj.tolist() == moved.gel_T_obj.tolist()


def test_solves_that_disagree_more_than_they_claim_are_weighed_down():
    nominal = recorded_rig(load_rig(), CLAIMED)
    sc = make_descent(nominal, n_states=30, seed=6, cam_lateral_sigma_m=1e-3, cam_depth_sigma_m=4e-3,
                      cam_rot_sigma_deg=0.6, touch=None)
    claims = dataclasses.replace(sc, cam_poses=[[dataclasses.replace(p, cov=p.cov / 9.0) for p in poses]
                                                 for poses in sc.cam_poses])   # 3x too confident
    est = Estimator(nominal, mode="vision")
    feed(est, claims, touch=False)
    final = est.update(relinearize_all=True)
    scale = est._calib.vision_scale[0]
    assert 4.0 < scale < 20.0, scale                                  # about the 9 the claims are off by
    R = final.world_T_obj[:3, :3]
    err = R.T @ (sc.world_T_obj[:3, 3] - final.world_T_obj[:3, 3])
    assert np.all(np.abs(err) < 4 * np.sqrt(np.diag(final.cov)[3:]))
