"""Which topic feeds which vtloc input, for ``vtloc inspect``: one ``Input`` per robot, camera colour and
depth, and the GelSight, with the topic and whether it is there.

A vtloc log needs no mapping (its topics are vtloc's, ``log_inputs``); a ROS 2 bag's inputs come from its
topic map (``ros2.inputs``), and there some are required.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from vtloc.fusion.log import topics

OK = "ok"


@dataclass
class Input:
    """One vtloc input and the topic that feeds it."""

    input: str                         # "robot kinematics", "camera rgbd color", ...
    role: str                          # kinematics, color, depth, camera_info, gelsight, tf_static
    sensor: str | None                 # the rig camera, for camera inputs
    topic: str | None
    msgtype: str | None = None
    messages: int = 0
    status: str = OK
    required: bool = False
    detail: str = ""

    @property
    def ok(self) -> bool:
        return self.status == OK

    def to_json(self) -> dict:
        return asdict(self)

    def line(self) -> str:
        where = self.topic or "(no topic)"
        why = "" if self.ok else f": {self.status}" + (f" ({self.detail})" if self.detail else "")
        return f"{self.input} <- {where}{why}"


def log_inputs(rig, info: dict) -> list[Input]:
    """The inputs of a vtloc log recorded with ``rig`` (None: only the robot and the GelSight), from its
    ``topic_info`` (topic -> TopicInfo)."""

    def make(name, role, sensor, topic):
        item = Input(name, role, sensor, topic)
        have = info.get(topic)
        if have is None:
            item.status = "missing"
        else:
            item.msgtype, item.messages = have.schema_name, have.messages
            item.status = OK if have.messages else "empty"
        return item

    robot = topics.ROBOT_STATE if topics.ROBOT_STATE in info or topics.ROBOT_POSE not in info else topics.ROBOT_POSE
    out = [make("robot kinematics", "kinematics", None, robot)]
    for cam in [] if rig is None else rig.cameras:
        out.append(make(f"camera {cam.name} color", "color", cam.name, topics.camera_color(cam.name)))
        if cam.has_depth:
            out.append(make(f"camera {cam.name} depth", "depth", cam.name, topics.camera_depth(cam.name)))
    out.append(make("gelsight", "gelsight", None, topics.gelsight_image()))
    return out
