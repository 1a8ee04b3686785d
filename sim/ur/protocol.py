"""RTDE wire format for the UR controller simulator (reference/ur_rtde_protocol.md).

Every package is ``uint16 size`` (big-endian, header included), ``uint8 type``, then a big-endian payload.
The variable type table follows Universal Robots' RTDE guide; ur-rtde decodes fields from its own copy of
it, so the simulator must answer with exactly these types.
"""

from __future__ import annotations

import re
import socket
import struct

# Package types
REQUEST_PROTOCOL_VERSION = 86   # 'V'
GET_URCONTROL_VERSION = 118     # 'v'
TEXT_MESSAGE = 77               # 'M'
DATA_PACKAGE = 85               # 'U'
SETUP_OUTPUTS = 79              # 'O'
SETUP_INPUTS = 73               # 'I'
START = 83                      # 'S'
PAUSE = 80                      # 'P'

# Controller states as RTDE reports them
RUNTIME_STOPPED, RUNTIME_PLAYING = 1, 2
ROBOT_MODE_RUNNING = 7
SAFETY_NORMAL, SAFETY_PROTECTIVE_STOP = 1, 3
SAFETY_BIT_NORMAL, SAFETY_BIT_PROTECTIVE_STOPPED = 1 << 0, 1 << 2

CONTROLLER_VERSION = (5, 11, 0, 0)   # an e-Series controller: ur-rtde then defaults to 500 Hz

FORMATS = {
    "VECTOR6D": ">6d", "VECTOR3D": ">3d", "VECTOR6INT32": ">6i", "VECTOR6UINT32": ">6I",
    "DOUBLE": ">d", "UINT64": ">Q", "UINT32": ">I", "INT32": ">i", "UINT8": ">B", "BOOL": ">?",
}

_VECTOR6D = {
    "target_q", "target_qd", "target_qdd", "target_current", "target_moment", "actual_q", "actual_qd",
    "actual_current", "joint_control_output", "actual_TCP_pose", "actual_TCP_speed", "actual_TCP_force",
    "target_TCP_pose", "target_TCP_speed", "joint_temperatures", "actual_joint_voltage", "ft_raw_wrench",
    "payload_inertia", "external_force_torque", "elbow_position", "elbow_velocity",
}
_VECTOR3D = {"actual_tool_accelerometer", "payload_cog", "tcp_offset"}
_DOUBLE = {
    "timestamp", "actual_execution_time", "speed_scaling", "target_speed_fraction", "actual_momentum",
    "actual_main_voltage", "actual_robot_voltage", "actual_robot_current", "standard_analog_input0",
    "standard_analog_input1", "standard_analog_output0", "standard_analog_output1", "payload",
    "speed_slider_fraction", "standard_analog_output_0", "standard_analog_output_1", "tool_analog_input0",
    "tool_analog_input1", "tool_output_current", "tool_temperature", "payload_mass",
}
_UINT32 = {
    "runtime_state", "robot_status_bits", "safety_status_bits", "speed_slider_mask",
    "output_bit_registers0_to_31", "output_bit_registers32_to_63", "input_bit_registers0_to_31",
    "input_bit_registers32_to_63", "analog_io_types", "tool_analog_input_types", "euromap67_input_bits",
    "euromap67_output_bits", "safety_status",
}
_UINT64 = {"actual_digital_input_bits", "actual_digital_output_bits"}
_INT32 = {"robot_mode", "safety_mode", "tool_mode", "tool_output_voltage"}
_UINT8 = {
    "standard_digital_output_mask", "standard_digital_output", "configurable_digital_output_mask",
    "configurable_digital_output", "tool_digital_output_mask", "tool_digital_output",
    "standard_analog_output_mask", "standard_analog_output_type", "tool_output_mode",
    "tool_digital_output0_mode", "tool_digital_output1_mode",
}
_VECTOR6INT32 = {"joint_mode"}


def variable_type(name: str) -> str:
    """The RTDE type of a variable, or ``NOT_FOUND`` (which makes ur-rtde refuse the recipe)."""
    for names, tp in ((_VECTOR6D, "VECTOR6D"), (_VECTOR3D, "VECTOR3D"), (_DOUBLE, "DOUBLE"),
                      (_UINT32, "UINT32"), (_UINT64, "UINT64"), (_INT32, "INT32"), (_UINT8, "UINT8"),
                      (_VECTOR6INT32, "VECTOR6INT32")):
        if name in names:
            return tp
    if re.fullmatch(r"(input|output)_int_register_\d+", name):
        return "INT32"
    if re.fullmatch(r"(input|output)_double_register_\d+", name):
        return "DOUBLE"
    if re.fullmatch(r"(input|output)_bit_register_\d+", name):
        return "BOOL"
    return "NOT_FOUND"


def pack(typ: int, payload: bytes = b"") -> bytes:
    return struct.pack(">HB", len(payload) + 3, typ) + payload


def _recv_exact(sock: socket.socket, n: int) -> bytes | None:
    buf = bytearray()
    while len(buf) < n:
        chunk = sock.recv(n - len(buf))
        if not chunk:
            return None
        buf.extend(chunk)
    return bytes(buf)


def read_package(sock: socket.socket) -> tuple[int, bytes] | None:
    """One (type, payload) package, or None when the peer closed the connection."""
    header = _recv_exact(sock, 3)
    if header is None:
        return None
    size, typ = struct.unpack(">HB", header)
    if size < 3:
        raise ConnectionError(f"RTDE package with impossible size {size}")
    payload = _recv_exact(sock, size - 3)
    if payload is None:
        return None
    return typ, payload


def encode_fields(types: list[str], values: list) -> bytes:
    out = bytearray()
    for tp, value in zip(types, values):
        fmt = FORMATS[tp]
        if fmt[1].isdigit():
            out += struct.pack(fmt, *value)
        else:
            out += struct.pack(fmt, value)
    return bytes(out)


def decode_fields(types: list[str], payload: bytes) -> list:
    values, offset = [], 0
    for tp in types:
        fmt = FORMATS[tp]
        size = struct.calcsize(fmt)
        vals = struct.unpack_from(fmt, payload, offset)
        offset += size
        values.append(list(vals) if fmt[1].isdigit() else vals[0])
    return values


def split_names(text: bytes) -> list[str]:
    return [n for n in text.decode("ascii", errors="replace").split(",") if n]


def default_value(tp: str):
    if tp.startswith("VECTOR6"):
        return [0] * 6 if "INT" in tp else [0.0] * 6
    if tp == "VECTOR3D":
        return [0.0] * 3
    if tp == "DOUBLE":
        return 0.0
    if tp == "BOOL":
        return False
    return 0
