"""Conversions between the 4×4 pose arrays of the frontends and ``gtsam.Pose3``.

The frontends work in 4×4 float64 arrays named ``a_T_b`` and never import GTSAM; every factor and the
estimator convert at this one boundary.
"""

from __future__ import annotations

import gtsam
import numpy as np

from vtloc.frontends.core.poses import check_matrix4


def to_pose3(T) -> gtsam.Pose3:
    """4×4 → ``gtsam.Pose3`` (checked: a finite rigid transform)."""
    return gtsam.Pose3(check_matrix4(T, "pose for Pose3"))


def from_pose3(P) -> np.ndarray:
    """``gtsam.Pose3`` → 4×4."""
    return np.asarray(P.matrix(), dtype=np.float64)
