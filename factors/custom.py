"""A guarded ``gtsam.CustomFactor`` over Pose3 variables.

GTSAM trusts a Python callback blindly: an unfilled Jacobian or a wrong row count segfaults, and a wrong
column count is silently accepted and corrupts the solve. Every custom factor in vtloc is therefore built
through :func:`guarded_custom_factor`, which checks the error and each Jacobian before handing them over,
and raises :class:`FactorShapeError` (naming the factor) instead.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import gtsam
import numpy as np

from vtloc.frontends.core.errors import VtlocError

POSE_DIM = 6

# error_fn(poses, want_jacobians) -> (error of shape (dim,), [dim×6 Jacobian per pose] or None)
PoseErrorFn = Callable[[list[gtsam.Pose3], bool], tuple[np.ndarray, list[np.ndarray] | None]]


class FactorShapeError(VtlocError):
    """A custom factor produced an error or Jacobian of the wrong shape, or non-finite values."""


def checked_error_and_jacobians(
    name: str, error_fn: PoseErrorFn, poses: Sequence[gtsam.Pose3], dim: int, want_jacobians: bool
) -> tuple[np.ndarray, list[np.ndarray] | None]:
    """Run ``error_fn`` and verify its output shapes; usable without GTSAM's factor machinery."""
    error, jacobians = error_fn(list(poses), want_jacobians)
    error = np.asarray(error, dtype=np.float64)
    if error.shape != (dim,):
        raise FactorShapeError(f"{name}: error has shape {error.shape}, expected ({dim},)")
    if not np.isfinite(error.sum()):
        raise FactorShapeError(f"{name}: error is not finite: {error.tolist()}")
    if not want_jacobians:
        return error, None
    if jacobians is None or len(jacobians) != len(poses):
        got = None if jacobians is None else len(jacobians)
        raise FactorShapeError(f"{name}: expected {len(poses)} Jacobians, got {got}")
    checked = []
    for i, J in enumerate(jacobians):
        J = np.asarray(J, dtype=np.float64)
        if J.shape != (dim, POSE_DIM):
            raise FactorShapeError(f"{name}: Jacobian {i} has shape {J.shape}, expected ({dim}, {POSE_DIM})")
        if not np.isfinite(J.sum()):
            raise FactorShapeError(f"{name}: Jacobian {i} is not finite")
        checked.append(J)
    return error, checked


def guarded_custom_factor(
    name: str, noise: gtsam.noiseModel.Base, keys: Sequence[int], error_fn: PoseErrorFn
) -> gtsam.CustomFactor:
    """A CustomFactor on Pose3 ``keys`` whose callback output is shape-checked against ``noise.dim()``."""
    dim = int(noise.dim())
    keys = [int(k) for k in keys]
    if len(set(keys)) != len(keys):
        raise FactorShapeError(f"{name}: duplicate keys {keys}")

    def callback(this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
        poses = [values.atPose3(k) for k in this.keys()]
        error, jacobians = checked_error_and_jacobians(name, error_fn, poses, dim, H is not None)
        if H is not None:
            for i, J in enumerate(jacobians):
                H[i] = J
        return error

    return gtsam.CustomFactor(noise, keys, callback)
