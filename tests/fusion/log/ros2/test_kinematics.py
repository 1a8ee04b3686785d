"""UR forward kinematics for /joint_states, and the transform tree the bag reader composes."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from vtloc.frontends.core.errors import ConfigError
from vtloc.frontends.core.poses import make_pose
from vtloc.fusion.log.ros2.kinematics import JOINT_NAMES, UR5E, joints_by_name, load_kinematics
from vtloc.fusion.log.ros2.tf_tree import TfTree

PI = math.pi
# the UR ROS 2 description's config/ur5e/default_kinematics.yaml (its published DH parameters as origins)
DESCRIPTION_DEFAULT = {"kinematics": {
    "shoulder": {"x": 0, "y": 0, "z": 0.1625, "roll": 0, "pitch": 0, "yaw": 0},
    "upper_arm": {"x": 0, "y": 0, "z": 0, "roll": PI / 2, "pitch": 0, "yaw": 0},
    "forearm": {"x": -0.425, "y": 0, "z": 0, "roll": 0, "pitch": 0, "yaw": 0},
    "wrist_1": {"x": -0.3922, "y": 0, "z": 0.1333, "roll": 0, "pitch": 0, "yaw": 0},
    "wrist_2": {"x": 0, "y": -0.0997, "z": -2.044e-11, "roll": PI / 2, "pitch": 0, "yaw": 0},
    "wrist_3": {"x": 0, "y": 0.0996, "z": -2.0441e-11, "roll": PI / 2, "pitch": PI, "yaw": PI},
    "hash": "calib_12345"}}


def dh_fk(q) -> np.ndarray:
    """The textbook UR5e DH forward kinematics (in the controller's base frame)."""
    a, d = [0, -0.425, -0.3922, 0, 0, 0], [0.1625, 0, 0, 0.1333, 0.0997, 0.0996]
    alpha = [PI / 2, 0, 0, PI / 2, -PI / 2, 0]
    T = np.eye(4)
    for i in range(6):
        ct, st, ca, sa = math.cos(q[i]), math.sin(q[i]), math.cos(alpha[i]), math.sin(alpha[i])
        T = T @ np.array([[ct, -st * ca, st * sa, a[i] * ct], [st, ct * ca, -ct * sa, a[i] * st],
                          [0, sa, ca, d[i]], [0, 0, 0, 1]])
    return T


def test_the_ur5e_model_is_the_dh_chain_and_the_description_file(tmp_path):
    path = tmp_path / "default_kinematics.yaml"
    path.write_text(yaml.safe_dump(DESCRIPTION_DEFAULT))
    from_file = load_kinematics(path)
    base_link_T_base = np.diag([-1.0, -1.0, 1.0, 1.0])        # base_link is the controller's base turned by pi
    rng = np.random.default_rng(0)
    for q in rng.uniform(-PI, PI, (20, 6)):
        np.testing.assert_allclose(UR5E.fk(q), base_link_T_base @ dh_fk(q), atol=1e-12)
        np.testing.assert_allclose(from_file.fk(q), UR5E.fk(q), atol=1e-9)
    upright = UR5E.fk([0, -PI / 2, 0, -PI / 2, 0, 0])           # the arm pointing up: d1 + a2 + a3 + d5
    np.testing.assert_allclose(upright[:3, 3], [0.0, 0.1333 + 0.0996, 0.1625 + 0.425 + 0.3922 + 0.0997],
                               atol=1e-12)


def test_a_dh_file_and_bad_files_named_by_key(tmp_path):
    dh = tmp_path / "dh.yaml"
    dh.write_text(yaml.safe_dump({"dh": {"a": [0, -0.425, -0.3922, 0, 0, 0],
                                         "d": [0.1625, 0, 0, 0.1333, 0.0997, 0.0996],
                                         "alpha": [PI / 2, 0, 0, PI / 2, -PI / 2, 0]}}))
    q = np.linspace(-1, 1, 6)
    np.testing.assert_allclose(load_kinematics(dh).fk(q), UR5E.fk(q), atol=1e-15)
    bad = tmp_path / "bad.yaml"
    broken = {"kinematics": {**DESCRIPTION_DEFAULT["kinematics"], "wrist_3": {"x": 0, "rol": 1}}}
    bad.write_text(yaml.safe_dump(broken))
    with pytest.raises(ConfigError, match=r"kinematics\.wrist_3: unknown key rol"):
        load_kinematics(bad)
    bad.write_text("kinematics: {shoulder: {x: 0}}\n")
    with pytest.raises(ConfigError, match="lacks upper_arm"):
        load_kinematics(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load_kinematics(tmp_path / "absent.yaml")


def test_joints_are_taken_by_name_in_any_order():
    q = np.arange(6) * 0.1
    order = [5, 0, 3, 1, 4, 2]
    names = [JOINT_NAMES[i] for i in order]
    assert np.array_equal(joints_by_name(names, q[order]), q)
    assert joints_by_name(names[:5], q[order][:5]) is None
    assert joints_by_name(["ur_" + n for n in names], q[order], tuple("ur_" + n for n in JOINT_NAMES)) is not None


def test_the_tree_composes_through_the_common_ancestor_and_reports_link_stamps():
    tree = TfTree()
    base_T_a = make_pose(t=(1.0, 0.0, 0.0))
    a_T_hand = make_pose(np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]), (0.0, 2.0, 0.0))
    base_T_cam = make_pose(t=(0.0, 0.0, 3.0))
    tree.set("base", "a", base_T_a, 10, static=False)
    tree.set("a", "hand", a_T_hand, 12, static=False)
    tree.set("base", "cam", base_T_cam, 0, static=True)
    found = tree.lookup("cam", "hand")
    np.testing.assert_allclose(found.a_T_b, np.linalg.inv(base_T_cam) @ base_T_a @ a_T_hand, atol=1e-15)
    assert (found.newest_ns, found.oldest_ns) == (12, 10) and found.dynamic_frames == {"a", "hand"}
    assert tree.lookup("cam", "elsewhere") is None
    assert tree.lookup("base", "base").newest_ns is None
