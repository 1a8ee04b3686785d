"""The estimates of a replay as a ROS 2 bag (``vtloc replay ... --ros2-out DIR``), for ROS tools.

The bag (MCAP storage, Jazzy types, written with rosbags) holds, per estimate in the replay's output:
``geometry_msgs/PoseWithCovarianceStamped`` on ``/vtloc/object_pose`` and the transform world →
``vtloc/object`` on ``/tf``; at the final estimate, ``visualization_msgs/MarkerArray`` on
``/vtloc/markers`` with the object mesh (a triangle list) at the estimate and the predicted contact point
(a sphere). The world frame is the input's: ``world`` for a vtloc log, the topic map's ``world_frame``
(``base_link``) for a bag, so the estimates join the recording's tf tree. The estimates are read back
from the replay's ``/estimate/diagnostics``, so the bag's pose is the JSON's exactly and its covariance
is the JSON's in ROS's order and axes (``messages.ros_covariance``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vtloc.frontends.core.errors import LogError
from vtloc.fusion.log import topics
from vtloc.fusion.log.codec import WORLD_FRAME
from vtloc.fusion.log.estimates import decode_estimate
from vtloc.fusion.log.reader import LogReader
from vtloc.fusion.log.ros2.messages import ros_covariance, split_ns, xyz_xyzw

POSE_TOPIC = "/vtloc/object_pose"
MARKERS_TOPIC = "/vtloc/markers"
OBJECT_FRAME = "vtloc/object"


@dataclass
class Ros2Export:
    path: str
    estimates: int
    world_frame: str


def check_ros2_out(path: str | Path) -> Path:
    """Refuse an output folder that exists (rosbags writes only new bags), before any work is done."""
    p = Path(path)
    if p.exists():
        raise LogError(f"--ros2-out {p}: exists already; a ROS 2 bag is written into a new folder")
    if not p.parent.exists():
        raise LogError(f"--ros2-out {p}: its folder {p.parent} does not exist")
    return p


def world_frame_of(metadata: dict) -> str:
    """The world frame of a replayed input: the topic map's for a bag, vtloc's own for a log."""
    entry = metadata.get("ros2_bag", {})
    try:
        return json.loads(entry["topic_map_json"])["world_frame"]
    except (KeyError, TypeError, ValueError):
        return WORLD_FRAME


class _Builder:
    def __init__(self):
        from rosbags.typesys import Stores, get_typestore

        self.ts = get_typestore(Stores.ROS2_JAZZY)
        self.T = self.ts.types

    def header(self, stamp_ns: int, frame: str):
        sec, nsec = split_ns(stamp_ns)
        return self.T["std_msgs/msg/Header"](stamp=self.T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
                                             frame_id=frame)

    def pose(self, T: np.ndarray):
        t, q = xyz_xyzw(T)
        return self.T["geometry_msgs/msg/Pose"](position=self.T["geometry_msgs/msg/Point"](x=t[0], y=t[1], z=t[2]),
                                                orientation=self.T["geometry_msgs/msg/Quaternion"](
                                                    x=q[0], y=q[1], z=q[2], w=q[3]))

    def pose_with_covariance(self, stamp_ns: int, frame: str, T: np.ndarray, cov: np.ndarray):
        pwc = self.T["geometry_msgs/msg/PoseWithCovariance"](pose=self.pose(T), covariance=ros_covariance(T, cov))
        return self.T["geometry_msgs/msg/PoseWithCovarianceStamped"](header=self.header(stamp_ns, frame), pose=pwc)

    def tf(self, stamp_ns: int, parent: str, child: str, T: np.ndarray):
        t, q = xyz_xyzw(T)
        transform = self.T["geometry_msgs/msg/Transform"](
            translation=self.T["geometry_msgs/msg/Vector3"](x=t[0], y=t[1], z=t[2]),
            rotation=self.T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]))
        stamped = self.T["geometry_msgs/msg/TransformStamped"](header=self.header(stamp_ns, parent),
                                                              child_frame_id=child, transform=transform)
        return self.T["tf2_msgs/msg/TFMessage"](transforms=[stamped])

    def marker(self, stamp_ns: int, frame: str, marker_id: int, kind: int, T: np.ndarray, scale, rgba,
               points=()):
        T_ = self.T
        Point, Color = T_["geometry_msgs/msg/Point"], T_["std_msgs/msg/ColorRGBA"]
        return T_["visualization_msgs/msg/Marker"](
            header=self.header(stamp_ns, frame), ns="vtloc", id=marker_id, type=kind, action=0, pose=self.pose(T),
            scale=T_["geometry_msgs/msg/Vector3"](x=scale[0], y=scale[1], z=scale[2]),
            color=Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]),
            lifetime=T_["builtin_interfaces/msg/Duration"](sec=0, nanosec=0), frame_locked=False,
            points=[Point(x=float(x), y=float(y), z=float(z)) for x, y, z in points], colors=[],
            texture_resource="", texture=T_["sensor_msgs/msg/CompressedImage"](
                header=self.header(0, ""), format="", data=np.zeros(0, np.uint8)),
            uv_coordinates=[], text="", mesh_resource="",
            mesh_file=T_["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, np.uint8)),
            mesh_use_embedded_materials=False)


def export_estimates(replay_out: str | Path, ros2_dir: str | Path, mesh, contact_obj=None) -> Ros2Export:
    """Write the estimates in the replay output ``replay_out`` as a ROS 2 bag into the new ``ros2_dir``.

    ``mesh`` (vertices and faces, object frame) is drawn at the final estimate, with ``contact_obj`` (the
    predicted contact point in the object frame) when given."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    out = check_ros2_out(ros2_dir)
    reader = LogReader(replay_out)
    frame = world_frame_of(reader.metadata)
    estimates = [decode_estimate(raw.data) for raw in reader.raw_messages([topics.ESTIMATE_DIAGNOSTICS])]
    b = _Builder()
    writer = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    try:
        pose_c = writer.add_connection(POSE_TOPIC, "geometry_msgs/msg/PoseWithCovarianceStamped", typestore=b.ts)
        tf_c = writer.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=b.ts)
        for est in estimates:
            writer.write(pose_c, est.stamp_ns, b.ts.serialize_cdr(
                b.pose_with_covariance(est.stamp_ns, frame, est.world_T_obj, est.covariance), pose_c.msgtype))
            writer.write(tf_c, est.stamp_ns, b.ts.serialize_cdr(
                b.tf(est.stamp_ns, frame, OBJECT_FRAME, est.world_T_obj), tf_c.msgtype))
        if estimates:
            final = estimates[-1]
            V = np.asarray(mesh.vertices, dtype=np.float64)
            F = np.asarray(mesh.faces, dtype=np.int64)
            markers = [b.marker(final.stamp_ns, frame, 0, 11, final.world_T_obj, (1.0, 1.0, 1.0),
                                (0.85, 0.85, 0.9, 0.8), V[F.reshape(-1)])]
            if contact_obj is not None:
                at = final.world_T_obj.copy()
                at[:3, 3] = (final.world_T_obj @ np.r_[np.asarray(contact_obj, dtype=np.float64), 1.0])[:3]
                markers.append(b.marker(final.stamp_ns, frame, 1, 2, at, (0.006, 0.006, 0.006), (0.1, 0.9, 0.2, 1.0)))
            marker_c = writer.add_connection(MARKERS_TOPIC, "visualization_msgs/msg/MarkerArray", typestore=b.ts)
            writer.write(marker_c, final.stamp_ns, b.ts.serialize_cdr(
                b.T["visualization_msgs/msg/MarkerArray"](markers=markers), marker_c.msgtype))
    except BaseException:
        writer.abort()
        raise
    writer.close()
    return Ros2Export(str(out), len(estimates), frame)
