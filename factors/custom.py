"""A guarded ``gtsam.CustomFactor`` over Pose3 (and small vector) variables.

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

# error_fn(values, want_jacobians) -> (error of shape (dim,), [dim×d_i Jacobian per variable] or None), where
# the values are gtsam.Pose3 (d_i = 6) or 1-D numpy vectors (d_i = their length), in key order
PoseErrorFn = Callable[[list, bool], tuple[np.ndarray, list[np.ndarray] | None]]


class FactorShapeError(VtlocError):
    """A custom factor produced an error or Jacobian of the wrong shape, or non-finite values."""


def checked_error_and_jacobians(
    name: str, error_fn: PoseErrorFn, poses: Sequence, dim: int, want_jacobians: bool,
    dims: Sequence[int] | None = None,
) -> tuple[np.ndarray, list[np.ndarray] | None]:
    """Run ``error_fn`` and verify its output shapes; usable without GTSAM's factor machinery. ``dims``:
    each variable's tangent size (default: all Pose3, 6)."""
    dims = list(dims) if dims is not None else [POSE_DIM] * len(poses)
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
    for i, (J, d) in enumerate(zip(jacobians, dims)):
        J = np.asarray(J, dtype=np.float64)
        if J.shape != (dim, d):
            raise FactorShapeError(f"{name}: Jacobian {i} has shape {J.shape}, expected ({dim}, {d})")
        if not np.isfinite(J.sum()):
            raise FactorShapeError(f"{name}: Jacobian {i} is not finite")
        checked.append(J)
    return error, checked


def guarded_custom_factor(
    name: str, noise: gtsam.noiseModel.Base, keys: Sequence[int], error_fn: PoseErrorFn,
    vector_sizes: dict[int, int] | None = None,
) -> gtsam.CustomFactor:
    """A CustomFactor on ``keys`` whose callback output is shape-checked against ``noise.dim()``.

    Every variable is a Pose3 unless ``vector_sizes`` names its position in ``keys`` with a vector length
    (a camera's time offset is a 1-vector)."""
    dim = int(noise.dim())
    keys = [int(k) for k in keys]
    if len(set(keys)) != len(keys):
        raise FactorShapeError(f"{name}: duplicate keys {keys}")
    vector_sizes = dict(vector_sizes or {})
    if any(not 0 <= i < len(keys) or n < 1 for i, n in vector_sizes.items()):
        raise FactorShapeError(f"{name}: bad vector sizes {vector_sizes} for {len(keys)} keys")
    dims = [vector_sizes.get(i, POSE_DIM) for i in range(len(keys))]

    def callback(this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
        poses = [np.asarray(values.atVector(k), dtype=np.float64) if i in vector_sizes else values.atPose3(k)
                 for i, k in enumerate(this.keys())]
        error, jacobians = checked_error_and_jacobians(name, error_fn, poses, dim, H is not None, dims)
        if H is not None:
            for i, J in enumerate(jacobians):
                H[i] = J
        return error

    return gtsam.CustomFactor(noise, keys, callback)
