"""Synthetic measurement scenarios for the estimator: truth in, measurements with known noise out.

No images are rendered: the measurements are drawn directly from the true poses, so the estimator can be
tested (and timed) against exactly known noise. A scenario is a straight descent of the hand onto an
object with wrist play about the wrist centre (as ``sim/motion.py`` models it), camera-pose measurements
from every camera, headings from the true camera motion, and a touch at the end.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from vtloc.factors.camera_pose import camera_frame_to_right_covariance
from vtloc.frontends.core.measurements import CamPose, Heading, Tactile, TactileCandidate
from vtloc.frontends.core.poses import adjoint, inverse, make_pose
from vtloc.frontends.core.records import RobotState
from vtloc.frontends.core.rig import RigConfig

FRAME_NS = 33_333_333
HAND_DOWN = Rotation.from_rotvec([np.pi, 0.0, 0.0]).as_matrix()  # hand z along world −z


@dataclass(frozen=True)
class TouchSpec:
    """A synthetic touch: its quality, its noise, and optional deliberate errors (gel frame)."""

    quality: str = "textured"                  # "textured" (rank 6), "ridge" (rank 5) or "flat" (rank 3)
    sigma_rot_deg: float = 0.05
    sigma_trans_m: float = 2e-5
    offset_rot_deg: float = 0.0                # a wrong touch: rotation error about the gel x axis
    offset_trans_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    unobserved_drift: tuple[float, ...] = (0.02, -0.015, 0.0, np.radians(10.0))  # flat: dx, dy (m), yaw (rad)


DEFAULT_TOUCH = TouchSpec()


@dataclass
class Scenario:
    rig: RigConfig
    world_T_obj: np.ndarray
    robot_states: list[RobotState]
    true_world_T_hand: list[np.ndarray]
    cam_poses: list[list[CamPose]]             # per robot state
    headings: list[list[Heading]]              # per robot state: POEs from the previous state to this one
    touch: Tactile | None = None
    touch_true_gel_T_obj: np.ndarray | None = None
    extra: dict = field(default_factory=dict)


def _play_pose(rotvec: np.ndarray, lever_m: float) -> np.ndarray:
    wrist = make_pose(t=(0.0, 0.0, -lever_m))
    return wrist @ make_pose(Rotation.from_rotvec(rotvec).as_matrix()) @ inverse(wrist)


def _exp_left(xi: np.ndarray) -> np.ndarray:
    """exp of a [ω, v] twist as a 4×4 (first order in v, exact in rotation; ample for mm-scale noise)."""
    import gtsam

    return np.asarray(gtsam.Pose3.Expmap(xi).matrix())


def _touch_information(spec: TouchSpec, gel_T_obj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(information in the right tangent of gel_T_obj, observed mask in gel-frame [ω, v] axes)."""
    observed = {
        "textured": [True] * 6,
        "ridge": [True, True, True, False, True, True],       # slides along the ridge (gel x)
        "flat": [True, True, False, False, False, True],      # two tilts and the distance
    }[spec.quality]
    sig = np.array([np.radians(spec.sigma_rot_deg)] * 3 + [spec.sigma_trans_m] * 3)
    lam_gel = np.diag(np.where(observed, 1.0 / sig**2, 0.0))
    Ad = adjoint(gel_T_obj)   # Λ_right = Ad(T)ᵀ Λ_left Ad(T), since Σ_right = Ad(T⁻¹) Σ_left Ad(T⁻¹)ᵀ
    info = Ad.T @ lam_gel @ Ad
    return 0.5 * (info + info.T), np.asarray(observed)


def make_descent(
    rig: RigConfig,
    n_states: int = 40,
    start_height_m: float = 0.6,
    contact_obj_m=(0.0, 0.0, 0.02),
    play_deg: float = 0.3,
    lever_m: float = 0.17,
    cameras: tuple[str, ...] = ("rgbd", "wide"),
    cam_rot_sigma_deg: float = 0.3,
    cam_lateral_sigma_m: float = 3e-4,
    cam_depth_sigma_m: float = 1.5e-3,
    poe_sigma_px: float = 2.0,
    touch: TouchSpec | None = DEFAULT_TOUCH,
    seed: int = 0,
) -> Scenario:
    """A straight descent from ``start_height_m`` above the contact point down to contact.

    Camera noise is drawn as a camera-frame (left) perturbation with the depth axis weakest and sigmas
    growing with distance (lateral ∝ d, depth ∝ d², relative to 0.35 m), then stated in the right tangent
    as ``CamPose`` requires; closer than a camera's ``color_min_range_m`` there is no pose measurement.
    POEs get isotropic pixel noise. The touch is at the last state.
    """
    rng = np.random.default_rng(seed)
    yaw = rng.uniform(-np.pi, np.pi)
    world_T_obj = make_pose(Rotation.from_rotvec([0.0, 0.0, yaw]).as_matrix(),
                            [0.5 + rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), 0.0])
    contact_world = (world_T_obj @ np.append(np.asarray(contact_obj_m, dtype=np.float64), 1.0))[:3]
    start = contact_world + np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), start_height_m])
    states, truths, cams_all, heads_all = [], [], [], []
    for i in range(n_states):
        s = i / (n_states - 1)
        fk = make_pose(HAND_DOWN, (1 - s) * start + s * contact_world)
        true = fk @ _play_pose(rng.normal(scale=np.radians(play_deg), size=3), lever_m)
        stamp = i * FRAME_NS
        states.append(RobotState(stamp, fk))
        truths.append(true)
        cams, heads = [], []
        for name in cameras:
            cam = rig.camera(name)
            hand_T_cam = cam.hand_T_cam.matrix()
            cam_T_obj = inverse(true @ hand_T_cam) @ world_T_obj
            if cam_T_obj[2, 3] >= cam.color_min_range_m:  # closer, blur and cropping ruin the edges
                cams.append(_cam_pose(rng, stamp, name, cam_T_obj, cam_rot_sigma_deg, cam_lateral_sigma_m,
                                      cam_depth_sigma_m))
            if i > 0:
                world_T_cam0 = truths[i - 1] @ hand_T_cam
                p = inverse(world_T_cam0)[:3, :3] @ ((true @ hand_T_cam)[:3, 3] - world_T_cam0[:3, 3])
                uvw = cam.K @ p
                poe = uvw[:2] / max(uvw[2], 1e-12) + rng.normal(scale=poe_sigma_px, size=2)
                # like the frontends, no POE when the play pushes it out of the image
                if p[2] > 0 and 0 <= poe[0] < cam.width and 0 <= poe[1] < cam.height:
                    heads.append(Heading(states[i - 1].stamp_ns, stamp, name, poe,
                                         np.eye(2) * poe_sigma_px**2, True, "synthetic"))
        cams_all.append(cams)
        heads_all.append(heads)
    scenario = Scenario(rig, world_T_obj, states, truths, cams_all, heads_all)
    if touch is not None:
        scenario.touch, scenario.touch_true_gel_T_obj = make_touch(rig, truths[-1], world_T_obj,
                                                                   states[-1].stamp_ns, touch, rng)
    return scenario


def _cam_pose(rng, stamp, name, cam_T_obj, rot_sigma_deg, lateral_sigma_m, depth_sigma_m) -> CamPose:
    d = cam_T_obj[2, 3] / 0.35
    sig = np.array([np.radians(rot_sigma_deg)] * 3 + [lateral_sigma_m * d, lateral_sigma_m * d, depth_sigma_m * d * d])
    meas = _exp_left(rng.normal(size=6) * sig) @ cam_T_obj
    cov = camera_frame_to_right_covariance(np.diag(sig**2), meas)
    return CamPose(stamp, name, meas, cov, cost=1.0, inlier_fraction=1.0, converged=True, method="synthetic")


def make_touch(rig: RigConfig, true_world_T_hand: np.ndarray, world_T_obj: np.ndarray, stamp_ns: int,
               spec: TouchSpec, rng: np.random.Generator) -> tuple[Tactile, np.ndarray]:
    """A Tactile with noise in its observed directions; a flat touch also drifts in the unobserved ones."""
    true_gel_T_obj = inverse(true_world_T_hand @ rig.hand_T_gel_matrix()) @ world_T_obj
    info, observed = _touch_information(spec, true_gel_T_obj)
    sig = np.array([np.radians(spec.sigma_rot_deg)] * 3 + [spec.sigma_trans_m] * 3)
    xi = np.where(observed, rng.normal(size=6) * sig, 0.0)
    if spec.quality == "flat":   # what a full 6-DoF alignment does on a featureless patch
        dx, dy, _, dyaw = spec.unobserved_drift
        xi = xi + np.array([0.0, 0.0, dyaw, dx, dy, 0.0])
    xi = xi + np.array([np.radians(spec.offset_rot_deg), 0.0, 0.0, *spec.offset_trans_m])
    meas = _exp_left(xi) @ true_gel_T_obj
    tactile = Tactile(stamp_ns, meas, info, spec.quality, contact_area_mm2=20.0, residual=0.1,
                      method="synthetic", candidates=[TactileCandidate(meas, 0.1)])
    return tactile, true_gel_T_obj


def feed(estimator, scenario: Scenario, touch: bool = True, update_each_state: bool = True) -> list:
    """Stream a scenario through an estimator in time order; returns the estimates of every update."""
    estimates = []
    for state, cams, heads in zip(scenario.robot_states, scenario.cam_poses, scenario.headings):
        estimator.add_robot_state(state)
        for m in cams:
            estimator.add_cam_pose(m)
        for h in heads:
            estimator.add_heading(h)
        if update_each_state:
            estimates.append(estimator.update())
    if touch and scenario.touch is not None:
        estimator.add_tactile(scenario.touch)
        estimates.append(estimator.update())
    return estimates
