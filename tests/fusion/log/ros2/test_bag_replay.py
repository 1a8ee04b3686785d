"""A ROS 2 bag of a sim approach replays to the replay of the original vtloc log (0.5 mm, 0.3 deg).

Three bags of the same log: MCAP storage with Jazzy's types (raw colour and depth), a Humble-style
sqlite3 bag without embedded definitions (JPEG colour, compressedDepth), and one whose arm pose comes
from /joint_states in shuffled joint order through the UR5e's forward kinematics. The first also writes
its estimates as a ROS 2 bag (``--ros2-out``), read back here with rosbags.
"""

from __future__ import annotations

import numpy as np
import pytest

from vtloc.fusion.eval.metrics import pose_error_mm_deg
from vtloc.fusion.log.estimates import decode_estimate
from vtloc.fusion.log.reader import LogReader
from vtloc.fusion.log.source import open_log
from vtloc.fusion.session.replay import replay_log

BAGS = {
    "jazzy_mcap": ({"storage": "mcap", "distro": "jazzy"}, {}),
    "humble_sqlite3": ({"storage": "sqlite3", "distro": "humble", "raw_rgbd": False, "compressed_depth_topic": True,
                        "humble": True}, {}),
    "joint_states_shuffled": ({"kinematics": "joint_states", "shuffle_joints": True},
                              {"kinematics": {"source": "joint_states"}}),
}


@pytest.mark.parametrize("name", list(BAGS))
def test_a_bag_replays_to_the_replay_of_its_log(name, bag_kit, log_replay, tmp_path):
    options, map_changes = BAGS[name]
    bag = bag_kit.write(tmp_path / name, **options)
    topic_map = bag_kit.map_file(name, **map_changes)
    ros2_out = tmp_path / "estimates_ros2" if name == "jazzy_mcap" else None
    reader = open_log(bag, topic_map)
    assert all(i.ok for i in reader.inputs), [i.line() for i in reader.inputs]
    if name == "humble_sqlite3":        # no definitions in the bag: the types come from Humble's store
        assert reader.types.distro == "humble" and reader.storage == "sqlite3"
        assert all(c.msgdef.data == "" for c in reader._connections)

    result = replay_log(bag, tmp_path / "out.mcap", modes=("fused",), topic_map=topic_map, ros2_out=ros2_out)
    err = pose_error_mm_deg(result.fused.world_T_obj, log_replay.fused.world_T_obj)
    print(f"{name}: bag replay vs log replay {err.trans_mm:.6f} mm, {err.rot_deg:.6f} deg")
    assert err.trans_mm < 0.5 and err.rot_deg < 0.3, err
    assert result.fused.constrained
    counts, log_counts = result.diagnostics["counts"], log_replay.diagnostics["counts"]
    for key in ("frames", "robot_states", "gelsight_frames"):
        assert counts[key] == log_counts[key], (key, counts, log_counts)
    assert result.diagnostics["reader_skipped"] == {} and result.diagnostics["missing"] == []

    # the output is a vtloc log: the bag's inputs on vtloc's topics, and the estimates
    with LogReader(tmp_path / "out.mcap") as out:
        assert {"/cam/rgbd/color", "/cam/rgbd/depth", "/cam/wide/color", "/gelsight/image", "/robot/state",
                "/estimate/diagnostics"} <= set(out.topics())
        assert out.rig == bag_kit.rig
        assert out.metadata["ros2_bag"]["topic_map"] == name
        logged = [decode_estimate(raw.data) for raw in out.raw_messages(["/estimate/diagnostics"])]
    if ros2_out is not None:
        _check_ros2_estimates(ros2_out, logged)


def _check_ros2_estimates(path, logged) -> None:
    """The --ros2-out bag read back with rosbags: pose and covariance are the JSON's."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    from vtloc.frontends.core.poses import from_quat_wxyz
    from vtloc.fusion.log.ros2.messages import ros_covariance, stamp_ns, vtloc_covariance

    ts = get_typestore(Stores.ROS2_JAZZY)
    poses, tfs, markers = [], [], []
    with Reader(path) as bag:
        for conn, _t, raw in bag.messages():
            msg = ts.deserialize_cdr(raw, conn.msgtype)
            {"/vtloc/object_pose": poses, "/tf": tfs, "/vtloc/markers": markers}[conn.topic].append(msg)
    assert len(poses) == len(tfs) == len(logged) > 0 and len(markers) == 1
    for msg, tf, est in zip(poses, tfs, logged):
        assert stamp_ns(msg.header) == est.stamp_ns and msg.header.frame_id == "base_link"
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        T = from_quat_wxyz([q.w, q.x, q.y, q.z], [p.x, p.y, p.z])
        assert np.array_equal(T[:3, 3], est.world_T_obj[:3, 3])
        np.testing.assert_allclose(T, est.world_T_obj, rtol=0, atol=1e-12)
        assert np.array_equal(msg.pose.covariance, ros_covariance(est.world_T_obj, est.covariance))
        np.testing.assert_allclose(vtloc_covariance(est.world_T_obj, msg.pose.covariance), est.covariance,
                                   rtol=1e-12, atol=1e-18)
        assert tf.transforms[0].child_frame_id == "vtloc/object"
    mesh, contact = markers[0].markers
    assert mesh.type == 11 and len(mesh.points) % 3 == 0 and len(mesh.points) > 0
    assert contact.type == 2
