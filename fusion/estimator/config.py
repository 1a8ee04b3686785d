"""Estimator settings, loaded strictly from ``configs/estimator/<name>.yaml``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from vtloc.frontends.core import typed_config

RobustKind = Literal["none", "huber"]


@dataclass(frozen=True)
class EstimatorConfig:
    # keyframes: a robot state becomes a keyframe after this much travel (or rotation) since the last one
    keyframe_travel_m: float = 0.003
    keyframe_rotation_deg: float = 1.0
    stamp_tolerance_ns: int = 500_000          # a measurement this close to a keyframe is taken at it
    robot_state_buffer: int = 512              # recent robot states kept to place measurements between keyframes
    max_state_gap_ns: int = 50_000_000         # no FK interpolation across a wider gap (dropped states)
    max_extrapolation_ns: int = 20_000_000     # FK extrapolated at most this far past the newest state
    # kinematics: the wrist play is a rotation about a pivot behind the TCP that FK does not see
    play_deg: float = 0.3
    play_pivot_hand_m: tuple[float, float, float] = (0.0, 0.0, -0.17)
    fk_translation_sigma_m: float = 1e-4
    odometry: bool = True
    odometry_rotation_sigma_deg: float = 0.6
    odometry_translation_sigma_m: float = 5e-4
    # object prior used only when the caller gives none: weak enough to never compete with a measurement
    weak_object_prior_rotation_sigma_rad: float = 3.0
    weak_object_prior_translation_sigma_m: float = 3.0
    underconstrained_sigma: float = 1e3       # reported sigma (m, rad) when nothing has seen the object
    # self-calibration: each camera's hand_T_cam and latency, and the gel mount, are variables with priors
    # from the rig's calibration_uncertainty block (False: the rig's values are taken as exact)
    self_calibration: bool = True
    # factors
    heading_min_baseline_m: float = 0.002     # FK camera travel below which a heading says nothing
    heading_min_sigma_rad: float = 1e-3       # floor on a bearing's angular sigma (POEs far off-image)
    camera_robust: RobustKind = "none"
    camera_huber_k: float = 3.0
    heading_robust: RobustKind = "huber"
    heading_huber_k: float = 3.0
    tactile_robust: RobustKind = "none"       # gating handles tactile outliers
    tactile_huber_k: float = 3.0
    tactile_rel_eig_tol: float = 1e-6         # information eigenvalues below this × the largest are unobserved
    tactile_max_information: float = 1e12     # cap: no direction is trusted beyond 1 µm / 1 µrad
    # gating
    gate_probability: float = 0.999
    gate_extra_updates: int = 2               # iSAM2 updates after adding/removing a tactile factor
    # iSAM2
    relinearize_threshold: float = 0.01
    relinearize_skip: int = 1
    max_live_keyframes: int = 150             # fixed lag: older keyframes are marginalized (0 = keep all)
    marginalize_chunk: int = 50               # how many of the oldest are marginalized at once
    # batch LM
    batch_max_iterations: int = 100
    batch_relative_error_tol: float = 1e-10

    def __post_init__(self):
        positive = (
            "keyframe_travel_m", "keyframe_rotation_deg", "play_deg", "fk_translation_sigma_m",
            "odometry_rotation_sigma_deg", "odometry_translation_sigma_m", "weak_object_prior_rotation_sigma_rad",
            "weak_object_prior_translation_sigma_m", "underconstrained_sigma", "camera_huber_k",
            "heading_huber_k", "tactile_huber_k", "tactile_rel_eig_tol", "tactile_max_information",
            "relinearize_threshold", "batch_relative_error_tol",
        )
        for key in positive:
            if not getattr(self, key) > 0:
                raise ValueError(f"{key}: must be positive, got {getattr(self, key)}")
        if not 0.5 < self.gate_probability < 1.0:
            raise ValueError(f"gate_probability: must be in (0.5, 1), got {self.gate_probability}")
        for key in ("stamp_tolerance_ns", "max_state_gap_ns", "max_extrapolation_ns"):
            if getattr(self, key) < 0:
                raise ValueError(f"{key}: must be non-negative, got {getattr(self, key)}")
        if self.max_live_keyframes < 0:
            raise ValueError(f"max_live_keyframes: must be non-negative, got {self.max_live_keyframes}")
        for key in ("robot_state_buffer", "relinearize_skip", "batch_max_iterations", "marginalize_chunk"):
            if getattr(self, key) < 1:
                raise ValueError(f"{key}: must be at least 1, got {getattr(self, key)}")
        if self.gate_extra_updates < 0:
            raise ValueError(f"gate_extra_updates: must be non-negative, got {self.gate_extra_updates}")
        if self.heading_min_sigma_rad < 0:
            raise ValueError(f"heading_min_sigma_rad: must be non-negative, got {self.heading_min_sigma_rad}")
        if self.heading_min_baseline_m < 0:
            raise ValueError(f"heading_min_baseline_m: must be non-negative, got {self.heading_min_baseline_m}")


def load_estimator_config(name_or_path: str | Path = "default") -> EstimatorConfig:
    """Load ``configs/estimator/<name>.yaml`` or a YAML path."""
    return typed_config.load_yaml(EstimatorConfig, typed_config.resolve_config("estimator", name_or_path))
