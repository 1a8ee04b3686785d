"""Check any factor's Jacobians (Pose3 and vector variables) against ``gtsam.utils.numerical_derivative``.

Used by the tests of every factor, and handy when writing a new one: it compares the whitened Jacobians
GTSAM actually receives (from ``linearize``) with central differences of the whitened error.
"""

from __future__ import annotations

import gtsam
import numpy as np
from gtsam.utils.numerical_derivative import numericalDerivative11


def whitened_error(factor: gtsam.NoiseModelFactor, values: gtsam.Values) -> np.ndarray:
    return np.asarray(factor.whitenedError(values), dtype=np.float64)


def _value(values: gtsam.Values, key: int):
    """A Pose3, or a vector variable as a 1-D array."""
    try:
        return values.atPose3(key)
    except RuntimeError:
        return np.asarray(values.atVector(key), dtype=np.float64)


def _dim(value) -> int:
    return 6 if isinstance(value, gtsam.Pose3) else int(np.asarray(value).size)


def analytic_jacobians(factor: gtsam.NoiseModelFactor, values: gtsam.Values) -> list[np.ndarray]:
    """Whitened Jacobians per key, as GTSAM linearizes the factor (robust kernels excluded)."""
    A = np.asarray(factor.linearize(values).jacobian()[0], dtype=np.float64)
    out, col = [], 0
    for key in factor.keys():
        d = _dim(_value(values, key))
        out.append(A[:, col:col + d])
        col += d
    return out


def numerical_jacobians(factor: gtsam.NoiseModelFactor, values: gtsam.Values, delta: float = 1e-5) -> list[np.ndarray]:
    out = []
    for key in factor.keys():
        def h(value, key=key) -> np.ndarray:
            probe = gtsam.Values(values)
            probe.update(key, value)
            return whitened_error(factor, probe)

        out.append(numericalDerivative11(h, _value(values, key), delta))
    return out


def max_relative_jacobian_error(factor: gtsam.NoiseModelFactor, values: gtsam.Values) -> float:
    """max over keys of ‖J_analytic − J_numeric‖ / max(‖J_numeric‖, 1e-12) (Frobenius norms)."""
    worst = 0.0
    for Ja, Jn in zip(analytic_jacobians(factor, values), numerical_jacobians(factor, values)):
        worst = max(worst, float(np.linalg.norm(Ja - Jn) / max(np.linalg.norm(Jn), 1e-12)))
    return worst


def pose_values(*poses, rng: np.random.Generator | None = None, scale: float = 0.0) -> gtsam.Values:
    """Values with keys 0..n-1 holding 4×4 ``poses``; with ``rng``, each retracted by N(0, scale²) noise."""
    from vtloc.factors.pose3 import to_pose3

    values = gtsam.Values()
    for key, pose in enumerate(poses):
        p = to_pose3(pose)
        values.insert(key, p if rng is None else p.retract(rng.normal(scale=scale, size=6)))
    return values
