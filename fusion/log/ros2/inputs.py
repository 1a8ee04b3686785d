"""Which topic of a bag feeds which vtloc input, and what is missing: the topic map applied to a bag.

``resolve_inputs`` takes the bag's topics (name → message type and count) and the map, and returns one
``Input`` per vtloc input: the robot kinematics, each rig camera's colour, depth and intrinsics, and the
GelSight. Each says its topic, its message type and a status (``ok``, or why not). A bag is replayable
when its kinematics and at least one camera colour or the GelSight are ``ok`` (``refusal`` says why
not, by name); everything else that is missing is reported and the replay goes on without it.
"""

from __future__ import annotations

from dataclasses import dataclass

from vtloc.fusion.log.inputs import Input
from vtloc.fusion.log.ros2.topic_map import TopicMap

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
TF_TYPE = "tf2_msgs/msg/TFMessage"
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"


@dataclass
class BagTopic:
    msgtypes: tuple[str, ...]
    messages: int


def _pick(candidates: list[str], topics: dict[str, BagTopic]) -> str:
    """The first candidate the bag has (the first one when it has none)."""
    return next((t for t in candidates if t in topics), candidates[0])


def _bind(name: str, role: str, sensor, candidates: list[str], wanted: tuple[str, ...],
          topics: dict[str, BagTopic], known, required: bool = False) -> Input:
    topic = _pick(candidates, topics)
    item = Input(name, role, sensor, topic, required=required)
    info = topics.get(topic)
    if info is None:
        item.status = "missing"
        item.detail = "looked for " + ", ".join(candidates) if len(candidates) > 1 else ""
        return item
    usable = [t for t in info.msgtypes if t in wanted]
    item.msgtype = usable[0] if usable else info.msgtypes[0]
    item.messages = info.messages
    reads = f"vtloc reads {' or '.join(wanted)} here"
    if not known(item.msgtype):
        item.status = "unknown type"
        item.detail = f"no definition of {item.msgtype} in the bag or the distribution's types; {reads}"
    elif not usable:
        item.status = "unsupported type"
        item.detail = f"{', '.join(info.msgtypes)}; {reads}"
    elif info.messages == 0:
        item.status = "empty"
    return item


def resolve_inputs(topic_map: TopicMap, rig_cameras: list[str], topics: dict[str, BagTopic], known) -> list[Input]:
    """The inputs of ``topic_map`` applied to a bag; ``known(msgtype)`` says whether a type can be read."""
    m = topic_map
    k = m.kinematics
    out = []
    if k.source == "joint_states":
        out.append(_bind("robot kinematics", "kinematics", None, [m.topic(k.joint_states_topic)],
                         (JOINT_STATE_TYPE,), topics, known, required=True))
    else:
        out.append(_bind("robot kinematics", "kinematics", None, [m.topic(k.tf_topic)], (TF_TYPE,), topics, known,
                         required=True))
    out.append(_bind("static transforms", "tf_static", None, [m.topic(m.tf_static_topic)], (TF_TYPE,), topics, known))
    for name in rig_cameras + sorted(set(m.cameras) - set(rig_cameras)):
        binding = m.cameras.get(name)
        if binding is None:
            out.append(Input(f"camera {name}", "color", name, None, status="not in the topic map"))
            continue
        ns = binding.namespace
        out.append(_bind(f"camera {name} color", "color", name, [m.topic(t, ns) for t in binding.color],
                         IMAGE_TYPES, topics, known))
        if binding.depth:
            out.append(_bind(f"camera {name} depth", "depth", name, [m.topic(t, ns) for t in binding.depth],
                             IMAGE_TYPES, topics, known))
        if binding.camera_info:
            out.append(_bind(f"camera {name} intrinsics", "camera_info", name, [m.topic(binding.camera_info, ns)],
                             (CAMERA_INFO_TYPE,), topics, known))
    if m.gelsight is not None:
        out.append(_bind("gelsight", "gelsight", None, [m.topic(t, m.gelsight.namespace) for t in m.gelsight.image],
                         IMAGE_TYPES, topics, known))
    else:
        out.append(Input("gelsight", "gelsight", None, None, status="not in the topic map"))
    return out


def refusal(inputs: list[Input]) -> list[str]:
    """Why a bag cannot be replayed (empty: it can): a required input that is not ok, or no camera colour
    and no GelSight at all."""
    lines = [i.line() for i in inputs if i.required and not i.ok]
    if not any(i.ok for i in inputs if i.role in ("color", "gelsight")):
        lines += [i.line() for i in inputs if i.role in ("color", "gelsight")]
        lines.append("no camera colour and no GelSight image to estimate from")
    return lines
