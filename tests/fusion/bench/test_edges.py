"""`bench edges` metrics: errors modulo declared symmetries, NEES, success."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vtloc.frontends.edges.projection import se3_exp
from vtloc.fusion.bench.edges import pose_errors, summarize


def _truth():
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", [170, 5, 30], degrees=True).as_matrix()
    T[:3, 3] = [0.01, -0.02, 0.3]
    return T


def test_errors_are_taken_modulo_the_symmetry_about_the_mesh_centre():
    pytest.importorskip("gtsam")
    truth = _truth()
    centre = np.array([0.0, 0.0, 0.004])                     # a pin's axis, 4 mm above the obj origin
    S = np.eye(4)
    S[:3, :3] = Rotation.from_rotvec([1.3, 0.0, 0.0]).as_matrix()
    S[:3, 3] = centre - S[:3, :3] @ centre
    rolled = truth @ S
    e = pose_errors(rolled, truth, None, "cinf_x", centre)
    assert e["rot_rad"] < np.radians(0.3) and e["lateral_m"] < 1e-4 and e["depth_m"] < 1e-4
    assert pose_errors(rolled, truth, None, "none")["rot_rad"] > 1.2
    flip = np.eye(4)
    flip[:3, :3] = np.diag([-1.0, -1.0, 1.0])
    assert pose_errors(truth @ flip, truth, None, "c2_z")["rot_rad"] < 1e-9


def test_nees_of_a_known_perturbation_and_the_success_rule():
    pytest.importorskip("gtsam")
    truth = _truth()
    sig = np.array([0.01, 0.01, 0.02, 0.001, 0.001, 0.004])
    xi = np.array([1.0, -2.0, 0.5, 1.0, 1.0, -1.0]) * sig      # NEES = 1 + 4 + 0.25 + 1 + 1 + 1
    e = pose_errors(truth @ se3_exp(xi), truth, np.diag(sig**2), "none")
    assert e["nees"] == pytest.approx(8.25, rel=1e-6)
    rows = [
        {"converged": True, "lateral_m": 0.001, "depth_m": 0.002, "rot_rad": np.radians(1), "nees": 5.0,
         "solve_ms": 10.0, "solve_cpu_ms": 5.0},
        {"converged": True, "lateral_m": 0.004, "depth_m": 0.004, "rot_rad": np.radians(1), "nees": 7.0,
         "solve_ms": 20.0},                                         # 5.7 mm: not a success
        {"converged": False, "solve_ms": 30.0},
    ]
    s = summarize(rows)
    assert s["success_rate"] == pytest.approx(1 / 3)
    assert s["converged_rate"] == pytest.approx(2 / 3)
    assert s["median_ms"] == 20.0 and s["nees_median"] == 6.0
