"""Factors with the calibration as variables: zero error at truth, Jacobians against numerical
derivatives (Pose3 and the latency 1-vector), the FK track's velocity, and shape guards."""

import gtsam
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vtloc.factors.calibration import FkTrack, calibrated_camera_factor, calibrated_tactile_factor
from vtloc.factors.custom import FactorShapeError, guarded_custom_factor
from vtloc.factors.heading import heading_factor
from vtloc.factors.jacobian_check import max_relative_jacobian_error, whitened_error
from vtloc.factors.noise import gaussian_from_covariance
from vtloc.factors.pose3 import to_pose3
from vtloc.factors.tactile import tactile_whitening
from vtloc.frontends.core.errors import MeasurementError
from vtloc.frontends.core.poses import inverse, make_pose


def _pose(rng, t_scale=0.5, r_scale=1.0):
    R = Rotation.from_rotvec(rng.normal(scale=r_scale, size=3)).as_matrix()
    return make_pose(R, rng.normal(scale=t_scale, size=3))


def _track(rng, n=40, period_ns=2_000_000):
    """A curving, accelerating FK trajectory sampled at 500 Hz."""
    stamps = 1_000_000_000 + period_ns * np.arange(n)
    s = (stamps - stamps[0]) / 1e9
    poses = [make_pose(Rotation.from_rotvec([0.3 * t, -0.2 * t * t, 0.1]).as_matrix(),
                       [0.5 + 0.1 * t, 0.05 * np.sin(8 * t), 1.0 - 0.3 * t - 0.4 * t * t]) for t in s]
    return FkTrack(stamps, poses)


def _values(*items):
    v = gtsam.Values()
    for k, x in enumerate(items):
        v.insert(k, to_pose3(x) if np.shape(x) == (4, 4) else np.asarray(x, dtype=np.float64))
    return v


def _spd(rng, n=6, scale=1e-4):
    A = rng.normal(size=(n, n))
    return scale * (A @ A.T + n * np.eye(n))


def test_fk_track_velocity_is_the_derivative_of_its_pose():
    track = _track(np.random.default_rng(0))
    t = float(track.stamps_ns[10]) + 700_000.0
    T, V = track.at(t)
    h = 1e3   # ns
    Tp, _ = track.at(t + h)
    Tm, _ = track.at(t - h)
    xi = gtsam.Pose3.Logmap(to_pose3(T).between(to_pose3(Tp))) - gtsam.Pose3.Logmap(to_pose3(T).between(to_pose3(Tm)))
    np.testing.assert_allclose(xi / (2 * h / 1e9), V, rtol=1e-4, atol=1e-6)
    with pytest.raises(MeasurementError):
        FkTrack([1, 1], [np.eye(4), np.eye(4)])
    still = FkTrack([5], [T])              # one state: the hand stands still
    np.testing.assert_array_equal(still.at(1e9)[0], T)
    assert not still.at(1e9)[1].any()


def test_calibrated_camera_factor_zero_at_truth_and_jacobians():
    rng = np.random.default_rng(1)
    track = _track(rng)
    for _ in range(5):
        stamp = int(track.stamps_ns[20]) + int(rng.integers(0, 1_000_000))
        tau = float(rng.uniform(0.0, 0.03))                        # exposure up to 30 ms before the stamp
        kf_fk = track.at(stamp - 5_000_000)[0]                      # the keyframe 5 ms earlier
        X = kf_fk @ make_pose(Rotation.from_rotvec(rng.normal(scale=0.005, size=3)).as_matrix(), [0, 0, 0])
        E, obj = _pose(rng, 0.1, 0.3), _pose(rng)
        world_T_cam = X @ inverse(kf_fk) @ track.at(stamp - 1e9 * tau)[0] @ E
        Z = inverse(world_T_cam) @ obj
        f = calibrated_camera_factor(0, 1, 2, 3, stamp, kf_fk, track, Z, gaussian_from_covariance(_spd(rng), "cov"))
        assert np.abs(whitened_error(f, _values(X, E, obj, [tau]))).max() < 1e-8
        perturbed = _values(to_pose3(X).retract(rng.normal(scale=0.02, size=6)).matrix(),
                            to_pose3(E).retract(rng.normal(scale=0.02, size=6)).matrix(),
                            to_pose3(obj).retract(rng.normal(scale=0.02, size=6)).matrix(), [tau + 0.004])
        assert max_relative_jacobian_error(f, perturbed) < 1e-5


def test_calibrated_tactile_factor_zero_at_truth_and_jacobians():
    rng = np.random.default_rng(2)
    info = _spd(rng, scale=1.0)
    info[5] *= 0.0
    info[:, 5] *= 0.0                                               # one unobserved direction: rank 5
    whitening = tactile_whitening(info)
    assert whitening.rank == 5
    for _ in range(5):
        X, A, G, obj = _pose(rng), _pose(rng, 0.01, 0.01), _pose(rng, 0.05, 0.2), _pose(rng)
        Z = inverse(X @ A @ G) @ obj
        f = calibrated_tactile_factor(0, 1, 2, A, Z, whitening, gtsam.noiseModel.Unit.Create(whitening.rank))
        assert np.abs(whitened_error(f, _values(X, G, obj))).max() < 1e-8
        perturbed = _values(*(to_pose3(T).retract(rng.normal(scale=0.02, size=6)).matrix() for T in (X, G, obj)))
        assert max_relative_jacobian_error(f, perturbed) < 1e-5


def test_heading_with_the_extrinsic_a_variable_zero_at_truth_and_jacobians():
    rng = np.random.default_rng(3)
    K = np.array([[457.0, 0, 319.5], [0, 457.0, 239.5], [0, 0, 1.0]])
    for _ in range(5):
        E = _pose(rng, 0.05, 0.1)
        Xa = make_pose(Rotation.from_rotvec(rng.normal(scale=0.1, size=3)).as_matrix(), [0.5, 0.0, 0.8])
        Xb = Xa @ make_pose(Rotation.from_rotvec(rng.normal(scale=0.01, size=3)).as_matrix(), [0.003, -0.002, 0.02])
        Da, Db = (make_pose(Rotation.from_rotvec(rng.normal(scale=0.003, size=3)).as_matrix(),
                            rng.normal(scale=0.001, size=3)) for _ in range(2))
        cam_a, cam_b = Xa @ Da @ E, Xb @ Db @ E
        travel = inverse(cam_a)[:3, :3] @ (cam_b[:3, 3] - cam_a[:3, 3])
        uv = (K @ travel)[:2] / (K @ travel)[2]
        f = heading_factor(0, 1, K, Da, Db, uv, np.eye(2), extrinsic_key=2)
        assert np.abs(whitened_error(f, _values(Xa, Xb, E))).max() < 1e-8
        perturbed = _values(*(to_pose3(T).retract(rng.normal(scale=0.01, size=6)).matrix() for T in (Xa, Xb, E)))
        assert max_relative_jacobian_error(f, perturbed) < 1e-5


def test_vector_variables_are_shape_guarded():
    noise = gtsam.noiseModel.Unit.Create(1)
    with pytest.raises(FactorShapeError, match="bad vector sizes"):
        guarded_custom_factor("t", noise, [0, 1], lambda v, w: (np.zeros(1), None), vector_sizes={2: 1})

    def wrong_columns(values, want):
        return np.zeros(1), [np.zeros((1, 6)), np.zeros((1, 6))]   # the vector's Jacobian must be 1×1

    f = guarded_custom_factor("t", noise, [0, 1], wrong_columns, vector_sizes={1: 1})
    with pytest.raises(FactorShapeError, match=r"Jacobian 1 has shape \(1, 6\), expected \(1, 1\)"):
        f.linearize(_values(np.eye(4), [0.0]))
