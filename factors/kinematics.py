"""Kinematics factors on the hand poses X_k = world_T_hand.

Forward kinematics does not see the wrist play, so the prior on each X_k is centred on the FK pose with a
rotation sigma equal to the play (about the wrist pivot), and consecutive keyframes are linked by the FK
delta as odometry. Both are built-in GTSAM factors (no Python callback in the inner loop).
"""

from __future__ import annotations

import gtsam
import numpy as np

from vtloc.factors.noise import gaussian_from_covariance, pivot_rotation_covariance
from vtloc.factors.pose3 import to_pose3
from vtloc.frontends.core.poses import inverse


def play_noise(play_rad: float, trans_sigma_m: float, pivot_hand_m) -> gtsam.noiseModel.Base:
    """Noise of an FK hand pose against the true one: play about the wrist pivot, plus FK translation noise."""
    return gaussian_from_covariance(
        pivot_rotation_covariance(play_rad, trans_sigma_m, pivot_hand_m), "kinematics prior covariance"
    )


def kinematics_prior(key: int, world_T_hand_fk: np.ndarray, noise: gtsam.noiseModel.Base) -> gtsam.PriorFactorPose3:
    """Prior on X_k at its forward-kinematics pose."""
    return gtsam.PriorFactorPose3(key, to_pose3(world_T_hand_fk), noise)


def kinematics_odometry(
    key_a: int, key_b: int, world_T_hand_a: np.ndarray, world_T_hand_b: np.ndarray, noise: gtsam.noiseModel.Base
) -> gtsam.BetweenFactorPose3:
    """Between factor X_a → X_b from the FK delta ``hand_a_T_hand_b``."""
    delta = inverse(world_T_hand_a) @ np.asarray(world_T_hand_b, dtype=np.float64)
    return gtsam.BetweenFactorPose3(key_a, key_b, to_pose3(delta), noise)
