"""The CustomFactor guard: wrong shapes raise FactorShapeError instead of segfaulting or corrupting."""

import gtsam
import numpy as np
import pytest

from vtloc.factors.custom import FactorShapeError, guarded_custom_factor


def _values():
    v = gtsam.Values()
    v.insert(1, gtsam.Pose3(gtsam.Rot3.Rz(0.1), np.array([0.1, 0.2, 0.3])))
    v.insert(2, gtsam.Pose3())
    return v


def _factor(error_len=3, jac_shape=(3, 6), n_jac=2, nan=False):
    def error_fn(poses, want):
        e = np.full(error_len, np.nan if nan else 0.5)
        return e, [np.ones(jac_shape) for _ in range(n_jac)] if want else None

    return guarded_custom_factor("probe", gtsam.noiseModel.Unit.Create(3), [1, 2], error_fn)


def test_correct_shapes_linearize():
    lin = _factor().linearize(_values())
    A, b = lin.jacobian()
    assert A.shape == (3, 12)
    np.testing.assert_allclose(A, 1.0)
    np.testing.assert_allclose(b, -0.5)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"error_len": 4}, "error has shape"),
        ({"jac_shape": (3, 5)}, r"Jacobian 0 has shape \(3, 5\)"),  # GTSAM would accept this silently
        ({"jac_shape": (2, 6)}, r"Jacobian 0 has shape \(2, 6\)"),  # GTSAM would segfault
        ({"n_jac": 1}, "expected 2 Jacobians"),
        ({"nan": True}, "not finite"),
    ],
)
def test_wrong_shape_is_refused(kwargs, match):
    f = _factor(**kwargs)
    with pytest.raises(FactorShapeError, match=match):
        f.linearize(_values())


def test_guard_raises_through_isam2_update():
    isam = gtsam.ISAM2()
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorPose3(1, gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 1.0)))
    graph.add(gtsam.PriorFactorPose3(2, gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 1.0)))
    graph.add(_factor(jac_shape=(3, 5)))
    with pytest.raises(FactorShapeError):
        isam.update(graph, _values())


def test_duplicate_keys_refused():
    with pytest.raises(FactorShapeError, match="duplicate"):
        guarded_custom_factor("dup", gtsam.noiseModel.Unit.Create(3), [1, 1], lambda p, w: (np.zeros(3), None))
