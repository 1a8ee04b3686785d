"""Hand-eye calibration on synthetic sessions (geometry only, seeded): accuracy against the truth, an
honest σ over seeds, the intrinsics refined, the closed forms compared, a hold off its kinematics dropped,
and the refusals that name their cause."""

import dataclasses

import numpy as np
import pytest

from vtloc.frontends.core.calibration_poses import ViewPlan
from vtloc.frontends.core.errors import ConfigError, InputError
from vtloc.frontends.core.poses import inverse, matrix_to_rotvec
from vtloc.frontends.core.rig import load_rig
from vtloc.fusion.calibrate.board import BoardDetector
from vtloc.fusion.calibrate.closed_form import METHODS
from vtloc.fusion.calibrate.hand_eye import HandEyeSettings, calibrate_from_session, check_cameras
from vtloc.fusion.calibrate.rig_out import with_hand_eye, write_rig

QUICK = {"views": 14, "frames": 8, "hold_mm": 0.1}


def _errors(syn, result, name):
    E = inverse(syn.true_hand_T_cam[name]) @ result.cameras[name].hand_T_cam
    xi = np.r_[matrix_to_rotvec(E[:3, :3]), E[:3, 3]]
    return 1e3 * np.linalg.norm(E[:3, 3]), np.degrees(np.linalg.norm(xi[:3])), xi / np.sqrt(
        np.diag(result.cameras[name].cov))


def _calibrate(syn, cameras=("rgbd", "wide"), **settings):
    return calibrate_from_session(syn.session, BoardDetector(syn.spec), syn.rig, list(cameras),
                                  HandEyeSettings(**settings))


def test_accurate_with_an_honest_sigma_over_seeds(synthetic):
    """1.5 mm / 0.45° mount errors, intrinsics off by 0.3 % and 1.5 px, 0.1 mm per hold, 0.2° of play per
    frame, 14 views: each camera within 0.6 mm and 0.1° (about 2σ along the optical axis, the weakest), and
    error/σ with an RMS between 0.5 and 2 over 3 seeds."""
    z = []
    for seed in range(3):
        syn = synthetic(seed=seed, **QUICK)
        result = _calibrate(syn)
        for name in ("rgbd", "wide"):
            mm, deg, zs = _errors(syn, result, name)
            assert mm < 0.6 and deg < 0.1, (seed, name, mm, deg)
            z.extend(zs)
            c = result.cameras[name]
            # the intrinsics come close to the true ones (the rig's were 0.3 % and 1.5 px off)
            assert np.all(np.abs(c.K - syn.true_K[name]) < [0.5, 0.5, 0.5, 0.5]), (c.K, syn.true_K[name])
            assert c.used_views == 14 and not [v for v in c.views if v.dropped]
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.5 <= rms <= 2.0, rms


def test_closed_forms_are_compared_and_fixed_intrinsics_are_kept(synthetic):
    syn = synthetic(seed=0, **QUICK)
    result = _calibrate(syn, cameras=("rgbd",), refine_intrinsics=False)
    c = result.cameras["rgbd"]
    assert sorted(f.method for f in c.closed_forms) == sorted(METHODS)
    scatters = [f.board_scatter_mm for f in c.closed_forms]
    assert scatters == sorted(scatters)                       # best (stillest board) first: it starts
    cam = syn.rig.camera("rgbd")
    np.testing.assert_allclose(c.K, [cam.fx, cam.fy, cam.cx, cam.cy], atol=1e-3)
    assert not c.intrinsics_refined


def test_a_hold_off_its_kinematics_is_dropped_and_named(synthetic):
    syn = synthetic(seed=1, off_hold=4, **QUICK)
    result = _calibrate(syn)
    for name in ("rgbd", "wide"):
        dropped = {v.hold: v.dropped for v in result.cameras[name].views if v.dropped}
        assert list(dropped) == [4] and "off its kinematics" in dropped[4]
        mm, deg, _z = _errors(syn, result, name)
        assert mm < 0.6 and deg < 0.15


def test_too_few_views_a_board_never_seen_and_one_pose_are_refused(synthetic):
    with pytest.raises(InputError, match=r"camera rgbd: only 5 usable views of the board \(need 6\)"):
        _calibrate(synthetic(seed=0, views=5, frames=6), cameras=("rgbd",))
    with pytest.raises(InputError, match=r"only 0 usable views .* views dropped: only 4 good frames"):
        _calibrate(synthetic(seed=0, views=8, frames=4), cameras=("rgbd",))
    syn = synthetic(seed=0, **QUICK)
    blind = dataclasses.replace(syn.session, detections={"rgbd": [], "wide": []})
    with pytest.raises(InputError, match=r"camera rgbd: the board .* was never detected"):
        calibrate_from_session(blind, BoardDetector(syn.spec), syn.rig, ["rgbd"])
    one_pose = synthetic(seed=0, views=8, frames=6, plan=ViewPlan(count=8, min_tilt_deg=0.0, max_tilt_deg=0.0,
                                                                    max_yaw_deg=0.0))
    with pytest.raises(InputError, match=r"nearly one pose .* degenerate rotation"):
        _calibrate(one_pose, cameras=("rgbd",))
    one_axis = synthetic(seed=0, views=8, frames=6, plan=ViewPlan(count=8, min_tilt_deg=0.0, max_tilt_deg=0.0))
    with pytest.raises(InputError, match="turns about one axis only"):
        _calibrate(one_axis, cameras=("rgbd",))
    with pytest.raises(ConfigError, match=r"camera left: rig 'ur5e_collocated' has no such camera \(has rgbd, wide\)"):
        check_cameras(load_rig(), ["rgbd", "left"])


def test_the_calibrated_rig_loads_back_with_its_sigma(synthetic, tmp_path):
    syn = synthetic(seed=2, **QUICK)
    result = _calibrate(syn)
    path = write_rig(with_hand_eye(syn.rig, result), tmp_path / "rig.yaml", header="a test")
    back = load_rig(path)
    for name in ("rgbd", "wide"):
        c = result.cameras[name]
        np.testing.assert_allclose(back.hand_T_cam_matrix(name), c.hand_T_cam, atol=1e-9)
        unc = back.calibration_uncertainty.camera(name)
        assert unc.hand_T_cam_sigma_mm == pytest.approx(float(np.max(c.sigma_mm)))
        assert unc.hand_T_cam_sigma_deg == pytest.approx(float(np.max(c.sigma_deg)))
        assert 0 < unc.focal_sigma_rel < 0.003 and 0 < unc.principal_point_sigma_px < 2.0
        assert back.camera(name).fx == pytest.approx(c.K[0])
    assert path.read_text().startswith("# a test\n")
