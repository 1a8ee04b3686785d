"""ROS 2 bags written with rosbags from a vtloc sim log, as a lab's rig would record them.

One short sim approach (the exact ``ideal`` scenario, 30 cm in 10 waypoints, with its touch) is recorded
once; ``bag_kit.write`` turns it into a bag with the default topic names of the common rig (UR driver
/tf base_link → tool0, realsense2_camera under /camera/camera, GelSight Mini on /gsmini/image_raw) plus
the rig's second camera on /wide, in any storage and distribution, with the faults the tests need.

The sim's robot states carry the exact FK pose but no joint angles (the sim has no arm model: its
joints are zeros), so for a /joint_states bag the joints are solved from the pose by inverse kinematics
on the UR5e model that the reader's forward kinematics uses: the bag's joints are consistent UR5e joints
whose FK is the log's pose to about 1e-12 m.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from vtloc.frontends.core.records import CameraFrame, GelSightFrame, RobotState
from vtloc.fusion.log.reader import LogReader
from vtloc.fusion.log.ros2.kinematics import JOINT_NAMES, UR5E
from vtloc.fusion.log.ros2.messages import split_ns, xyz_xyzw
from vtloc.fusion.session.replay import replay_log

SHORT = {"start_height_m": 0.3, "waypoints": 10}
RS = "/camera/camera"
WIDE = "/wide"
FRAMES = {"rgbd": "camera_color_optical_frame", "wide": "wide_optical_frame"}
BASE_T_BASE_LINK = np.diag([-1.0, -1.0, 1.0, 1.0])     # the UR's controller base is base_link turned by pi


def ik(target: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """UR5e joints whose forward kinematics is ``target`` (base_link_T_tool0), from a nearby seed."""
    R_t = target[:3, :3]

    def residual(q):
        T = UR5E.fk(q)
        rot = Rotation.from_matrix(R_t.T @ T[:3, :3]).as_rotvec()
        return np.r_[T[:3, 3] - target[:3, 3], 0.1 * rot]

    sol = least_squares(residual, seed, xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=200)
    T = UR5E.fk(sol.x)
    assert np.abs(T - target).max() < 1e-10, np.abs(T - target).max()
    return sol.x


def down_seed(target: np.ndarray) -> np.ndarray:
    """An elbow-up, wrist-down solution for the first pose, from a few starting guesses."""
    for q0 in ([0.0, -1.2, 1.5, -1.9, -1.57, 0.0], [np.pi, -1.2, 1.5, -1.9, -1.57, 0.0],
               [0.0, -1.9, -1.5, -1.2, 1.57, 0.0]):
        try:
            return ik(target, np.asarray(q0))
        except AssertionError:
            continue
    raise AssertionError("no IK solution for the first pose")


class BagWriter:
    """rosbags' writer with the message builders of the rig's topics."""

    def __init__(self, path: Path, storage: str, distro: str):
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore

        self.ts = get_typestore(Stores.ROS2_HUMBLE if distro == "humble" else Stores.ROS2_JAZZY)
        self.T = self.ts.types
        plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
        self.writer = Writer(path, version=8 if distro == "humble" else 9, storage_plugin=plugin)
        self.writer.open()
        self.conns: dict[str, object] = {}

    def write(self, topic: str, msgtype: str, msg, log_time: int) -> None:
        if topic not in self.conns:
            self.conns[topic] = self.writer.add_connection(topic, msgtype, typestore=self.ts)
        self.writer.write(self.conns[topic], int(log_time), self.ts.serialize_cdr(msg, msgtype))

    def add_connection_only(self, topic: str, msgtype: str, **kw) -> None:
        self.conns[topic] = self.writer.add_connection(topic, msgtype, **kw)

    def close(self) -> None:
        self.writer.close()

    def header(self, stamp_ns: int, frame: str):
        sec, nsec = split_ns(stamp_ns)
        return self.T["std_msgs/msg/Header"](stamp=self.T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
                                             frame_id=frame)

    def transform(self, stamp_ns: int, parent: str, child: str, T: np.ndarray):
        t, q = xyz_xyzw(T)
        V, Q = self.T["geometry_msgs/msg/Vector3"], self.T["geometry_msgs/msg/Quaternion"]
        return self.T["geometry_msgs/msg/TransformStamped"](
            header=self.header(stamp_ns, parent), child_frame_id=child,
            transform=self.T["geometry_msgs/msg/Transform"](translation=V(x=t[0], y=t[1], z=t[2]),
                                                            rotation=Q(x=q[0], y=q[1], z=q[2], w=q[3])))

    def tf(self, transforms):
        return self.T["tf2_msgs/msg/TFMessage"](transforms=transforms)

    def image(self, stamp_ns: int, frame: str, arr: np.ndarray, encoding: str):
        arr = np.ascontiguousarray(arr)
        return self.T["sensor_msgs/msg/Image"](
            header=self.header(stamp_ns, frame), height=arr.shape[0], width=arr.shape[1], encoding=encoding,
            is_bigendian=0, step=arr.strides[0], data=np.frombuffer(arr.tobytes(), np.uint8))

    def compressed(self, stamp_ns: int, frame: str, data: bytes, fmt: str):
        return self.T["sensor_msgs/msg/CompressedImage"](header=self.header(stamp_ns, frame), format=fmt,
                                                          data=np.frombuffer(data, np.uint8))

    def camera_info(self, stamp_ns: int, frame: str, cam):
        K = [cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0]
        P = [cam.fx, 0.0, cam.cx, 0.0, 0.0, cam.fy, cam.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
        roi = self.T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        return self.T["sensor_msgs/msg/CameraInfo"](
            header=self.header(stamp_ns, frame), height=cam.height, width=cam.width, distortion_model="plumb_bob",
            d=np.asarray(cam.distortion, float), k=np.asarray(K), r=np.eye(3).reshape(-1), p=np.asarray(P),
            binning_x=0, binning_y=0, roi=roi)

    def joint_state(self, stamp_ns: int, names, positions):
        return self.T["sensor_msgs/msg/JointState"](
            header=self.header(stamp_ns, ""), name=list(names), position=np.asarray(positions, float),
            velocity=np.zeros(0), effort=np.zeros(0))


def compressed_depth(depth_mm: np.ndarray) -> bytes:
    """The compressedDepth transport's payload for 16UC1: a 12-byte config header, then a 16-bit PNG."""
    import struct

    import cv2

    ok, png = cv2.imencode(".png", depth_mm)
    assert ok
    return struct.pack("<iff", 0, 0.0, 0.0) + png.tobytes()


def humble_layout(bag: Path) -> None:
    """Make a rosbags sqlite3 bag look like Humble's: metadata version 5, storage schema 3, no embedded
    message definitions and no type hashes (the reader must take the types from the Humble store)."""
    meta_path = bag / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    info = meta["rosbag2_bagfile_information"]
    info["version"] = 5
    for key in ("custom_data", "ros_distro"):
        info.pop(key, None)
    for entry in info["topics_with_message_count"]:
        entry["topic_metadata"].pop("type_description_hash", None)
    meta_path.write_text(yaml.safe_dump(meta))
    db = next(bag.glob("*.db3"))
    with sqlite3.connect(db) as con:
        con.execute("DROP TABLE message_definitions")
        con.execute("ALTER TABLE topics DROP COLUMN type_description_hash")
        con.execute("UPDATE schema SET schema_version = 3, ros_distro = 'humble'")


class BagKit:
    """``write(out, **options)``: the sim log as a ROS 2 bag (see ``write``); ``map_file``: the default
    topic map plus the wide camera."""

    def __init__(self, log_path: Path, tmp: Path):
        self.log_path = log_path
        self.tmp = tmp
        with LogReader(log_path) as reader:
            self.rig = reader.rig
            self.records = [r for r in reader.records() if isinstance(r, (RobotState, CameraFrame, GelSightFrame))]
        # the log's own JPEG bytes, kept before any frame is decoded
        self.jpeg = {(r.camera_id, r.stamp_ns): r.compressed for r in self.records if isinstance(r, CameraFrame)}
        self._joints = None

    def joints(self) -> list[np.ndarray]:
        """Consistent UR5e joints for every robot state (solved once)."""
        if self._joints is None:
            states = [r for r in self.records if isinstance(r, RobotState)]
            q = down_seed(states[0].world_T_hand)
            self._joints = []
            for state in states:
                q = ik(state.world_T_hand, q)
                self._joints.append(q)
        return self._joints

    def map_file(self, name: str = "with_wide", wide: bool = True, **changes) -> Path:
        """The default topic map, with the wide camera bound to /wide unless ``wide`` is False; ``changes``
        update top-level keys (a mapping updates the mapping there)."""
        from vtloc.frontends.core.typed_config import config_dir, to_dict

        data = yaml.safe_load((config_dir() / "ros2" / "default.yaml").read_text())
        data["name"] = name
        # the log's own rig (a sim log's rig claims the lab's calibration uncertainty), so that the bag and
        # the log replay with the same priors
        rig_path = self.tmp / "log_rig.yaml"
        rig_path.write_text(yaml.safe_dump(to_dict(self.rig)))
        data["rig"] = str(rig_path)
        if wide:
            data["cameras"]["wide"] = {"namespace": WIDE, "color": ["image_raw", "image_raw/compressed"],
                                       "camera_info": "camera_info", "frame": FRAMES["wide"]}
        for key, value in changes.items():
            if isinstance(value, dict) and isinstance(data.get(key), dict):
                data[key].update(value)
            else:
                data[key] = value
        path = self.tmp / f"{name}.yaml"
        path.write_text(yaml.safe_dump(data))
        return path

    def write(self, out: Path, *, storage: str = "mcap", distro: str = "jazzy", kinematics: str = "tf",
              raw_rgbd: bool = True, compressed_depth_topic: bool = False, shuffle_joints: bool = False,
              drop: tuple[str, ...] = (), empty_tf: bool = False, zero_gelsight_stamps: bool = False,
              unknown_topic: bool = False, humble: bool = False) -> Path:
        """The bag. ``kinematics``: ``tf`` (/tf base_link → tool0), ``tool0_controller`` (/tf base →
        tool0_controller, as the UR driver publishes the controller's TCP) or ``joint_states`` (IK joints, in
        a random order per message with ``shuffle_joints``); ``drop``: topics left out; ``empty_tf``: a /tf
        topic without messages; ``unknown_topic``: a topic of a type no store knows."""
        w = BagWriter(out, storage, distro)
        rng = np.random.default_rng(5)
        rig = self.rig
        joints = iter(self.joints()) if kinematics == "joint_states" else None
        first = self.records[0].stamp_ns
        static = [w.transform(first, "tool0", FRAMES[c.name], c.hand_T_cam.matrix()) for c in rig.cameras]
        static.append(w.transform(first, "tool0", "gel", rig.hand_T_gel_matrix()))

        def put(topic, msgtype, msg, t):
            if topic not in drop:
                w.write(topic, msgtype, msg, t)

        put("/tf_static", "tf2_msgs/msg/TFMessage", w.tf(static), first)
        if empty_tf:
            w.add_connection_only("/tf", "tf2_msgs/msg/TFMessage", typestore=w.ts)
        if unknown_topic:
            msgdef = "float64 pressure\nstring note\n"
            w.add_connection_only("/lab/gripper_state", "lab_msgs/msg/GripperState", msgdef=msgdef,
                                  rihs01="RIHS01_" + "0" * 64)
            w.writer.write(w.conns["/lab/gripper_state"], first, b"\x00\x01\x00\x00" + b"\x00" * 16)
        for rec in self.records:
            t = rec.stamp_ns
            if isinstance(rec, RobotState):
                if kinematics == "joint_states":
                    q = next(joints)
                    order = rng.permutation(6) if shuffle_joints else np.arange(6)
                    put("/joint_states", "sensor_msgs/msg/JointState",
                        w.joint_state(t, [JOINT_NAMES[i] for i in order], q[order]), t)
                elif kinematics == "tool0_controller":     # the driver's TCP, in the controller's base frame
                    tf = w.tf([w.transform(t, "base", "tool0_controller", BASE_T_BASE_LINK @ rec.world_T_hand)])
                    put("/tf", "tf2_msgs/msg/TFMessage", tf, t)
                elif not empty_tf:
                    tf = w.tf([w.transform(t, "base_link", "tool0", rec.world_T_hand)])
                    put("/tf", "tf2_msgs/msg/TFMessage", tf, t)
            elif isinstance(rec, CameraFrame):
                cam = rig.camera(rec.camera_id)
                frame = FRAMES[cam.name]
                ns = RS if cam.name == "rgbd" else WIDE
                info_topic = f"{ns}/color/camera_info" if cam.name == "rgbd" else f"{ns}/camera_info"
                put(info_topic, "sensor_msgs/msg/CameraInfo", w.camera_info(t, frame, cam), t)
                color = f"{ns}/color/image_raw" if cam.name == "rgbd" else f"{ns}/image_raw"
                if cam.name == "rgbd" and raw_rgbd:
                    put(color, "sensor_msgs/msg/Image", w.image(t, frame, rec.rgb, "rgb8"), t)
                else:
                    put(color + "/compressed", "sensor_msgs/msg/CompressedImage",
                        w.compressed(t, frame, self.jpeg[cam.name, t], "rgb8; jpeg compressed bgr8"), t)
                if rec.depth_mm is not None:
                    depth = f"{RS}/aligned_depth_to_color/image_raw"
                    if compressed_depth_topic:
                        put(depth + "/compressedDepth", "sensor_msgs/msg/CompressedImage",
                            w.compressed(t, frame, compressed_depth(rec.depth_mm), "16UC1; compressedDepth png"), t)
                    else:
                        put(depth, "sensor_msgs/msg/Image", w.image(t, frame, rec.depth_mm, "16UC1"), t)
            elif isinstance(rec, GelSightFrame):
                bgr = np.ascontiguousarray(rec.image[:, :, ::-1])
                stamp = 0 if zero_gelsight_stamps else t
                put("/gsmini/image_raw", "sensor_msgs/msg/Image", w.image(stamp, "gsmini", bgr, "bgr8"), t)
        w.close()
        if humble:
            humble_layout(out)
        return out


@pytest.fixture(scope="session")
def sim_log(tmp_path_factory) -> Path:
    from vtloc.fusion.session.sim import record_sim_run

    path = tmp_path_factory.mktemp("ros2_sim") / "approach.mcap"
    record_sim_run(path, "box_cutter", "ideal", seed=0, scenario_overrides=SHORT)
    return path


@pytest.fixture(scope="session")
def log_replay(sim_log, tmp_path_factory):
    """``vtloc replay`` of the original log (the fused mode: the one the bag replays are held to)."""
    return replay_log(sim_log, tmp_path_factory.mktemp("ros2_log_replay") / "out.mcap", modes=("fused",))


@pytest.fixture(scope="session")
def bag_kit(sim_log, tmp_path_factory) -> BagKit:
    return BagKit(sim_log, tmp_path_factory.mktemp("ros2_bags"))
