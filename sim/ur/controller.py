"""A UR e-Series controller simulator that speaks the real protocols on loopback.

It serves RTDE (30004), the dashboard (29999) and the script port (30003) well enough for ur-rtde
1.6.5's ``RTDEReceiveInterface`` and ``RTDEControlInterface``, and executes their motion commands on a
kinematic TCP state at the controller rate. The wrist play rotates the *true* pose (for rendering the sim
cameras) and never the reported one, exactly as forward kinematics cannot see it on a real arm.

It runs in its own process (ur-rtde's constructors block while holding the GIL): use ``ControllerSim``.
Only loopback addresses are accepted.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import multiprocessing as mp
import socket
import threading
import time

import numpy as np

from vtloc.frontends.core import poses
from vtloc.sim.ur import protocol as rp
from vtloc.sim.ur.servers import ProtocolServers

log = logging.getLogger(__name__)

RTDE_PORT, DASHBOARD_PORT, SCRIPT_PORT = 30004, 29999, 30003
CONTROL_RATE_HZ = 500.0

# Commands of ur-rtde's control script (input_int_register_0) and their argument layout.
NO_CMD, MOVEJ, MOVEL, SPEEDL, SERVOJ, SPEED_STOP, SERVO_STOP, SERVOL, STOPL, STOPJ = 0, 1, 3, 10, 11, 15, 16, 24, 33, 34
MOVE_PATH, STOP_SCRIPT = 2, 255
MOTION_COMMANDS = {MOVEJ: "moveJ", MOVEL: "moveL", SPEEDL: "speedL", SERVOJ: "servoJ", SERVOL: "servoL",
                   MOVE_PATH: "movePath"}
STOP_COMMANDS = {SPEED_STOP: "speedStop", SERVO_STOP: "servoStop", STOPL: "stopL", STOPJ: "stopJ",
                 STOP_SCRIPT: "stopScript"}
REALTIME = {SPEEDL, SERVOJ, SERVOL}

# The simulator publishes the true TCP pose (with play) in these output registers, so that simulated
# cameras in another process can render what the hand really sees. A real controller leaves them alone.
TRUTH_REGISTERS = tuple(f"output_double_register_{i}" for i in range(12, 18))

ROBOT_MODE_RUNNING = rp.ROBOT_MODE_RUNNING
RUNTIME_STOPPED = rp.RUNTIME_STOPPED
SAFETY_NORMAL, SAFETY_PROTECTIVE_STOP = rp.SAFETY_NORMAL, rp.SAFETY_PROTECTIVE_STOP
SAFETY_BIT_NORMAL, SAFETY_BIT_PROTECTIVE_STOPPED = rp.SAFETY_BIT_NORMAL, rp.SAFETY_BIT_PROTECTIVE_STOPPED


def check_loopback(address: str) -> str:
    ip = ipaddress.ip_address(address)
    if ip.version != 4 or not ip.is_loopback:
        raise ValueError(f"controller simulator binds to IPv4 loopback (127.x.x.x) only, not {address!r}")
    return address


def _listener(address: str, port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind((address, port))
    s.listen(4)
    s.settimeout(0.2)
    return s


def _fake_joints(tcp: np.ndarray) -> list[float]:
    """Plausible joint angles for a TCP pose (the simulator keeps no arm model; only FK pose matters)."""
    base = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
    return (base + 0.5 * np.tanh(np.asarray(tcp, dtype=np.float64))).tolist()


class ControllerCore(ProtocolServers):
    """The simulated controller: protocol servers and the motion loop, inside the simulator process."""

    def __init__(self, address: str, start_pose6, play_deg: float, seed: int, rate_hz: float = CONTROL_RATE_HZ):
        self.address = check_loopback(address)
        self.rate_hz = rate_hz
        self.lock = threading.RLock()
        self.t0 = time.monotonic()
        self.tcp = np.asarray(start_pose6, dtype=np.float64).copy()
        self.tcp_speed = np.zeros(6)
        self.play_deg = float(play_deg)
        self.play_lever_m = 0.17
        self.rng = np.random.default_rng(seed)
        self.play_R = np.eye(3)
        self.inputs: dict[str, object] = {}
        self.outputs: dict[str, object] = {"output_int_register_0": 0}
        self.runtime_state = RUNTIME_STOPPED
        self.safety_mode = SAFETY_NORMAL
        self.safety_bits = SAFETY_BIT_NORMAL
        self.script_running = False
        self.stream_stopped = False
        self.dropped = False
        self.running = True
        self.motion: dict | None = None
        self.cmd_state = "idle"
        self.command_log: list[dict] = []
        self.sockets: list[socket.socket] = []

    # ----- state the RTDE outputs report -------------------------------------------------------------
    def now(self) -> float:
        return time.monotonic() - self.t0

    def value(self, name: str):
        with self.lock:
            if name == "timestamp":
                return self.now()
            if name in ("actual_TCP_pose", "target_TCP_pose"):
                return self.tcp.tolist()
            if name in ("actual_TCP_speed", "target_TCP_speed"):
                return self.tcp_speed.tolist()
            if name in ("actual_q", "target_q"):
                return _fake_joints(self.tcp)
            if name in TRUTH_REGISTERS:  # sim only: the true pose with play, like a motion-capture feed
                return poses.to_rtde(np.asarray(self.true_pose()))[TRUTH_REGISTERS.index(name)]
            if name == "runtime_state":
                return self.runtime_state
            if name == "robot_mode":
                return ROBOT_MODE_RUNNING
            if name == "safety_mode":
                return self.safety_mode
            if name == "safety_status_bits":
                return self.safety_bits
            if name == "robot_status_bits":
                return 0b1111  # power on, program running bits as a live robot reports them
            if name in ("speed_scaling", "target_speed_fraction"):
                return 1.0
            if name in self.outputs:
                return self.outputs[name]
            return rp.default_value(rp.variable_type(name))

    def true_pose(self) -> list[list[float]]:
        """``world_T_hand`` including the wrist play, as a 4×4 list."""
        with self.lock:
            # the play rotates the hand about the wrist, a lever arm behind the TCP along -z
            pivot = np.array([0.0, 0.0, -self.play_lever_m])
            play = poses.make_pose(self.play_R, pivot - self.play_R @ pivot)
            return (poses.from_rtde(self.tcp) @ play).tolist()

    def log_command(self, name: str, args: list[float]) -> None:
        entry = {"t": self.now(), "command": name, "args": [float(a) for a in args]}
        self.command_log.append(entry)
        log.debug("command %s", json.dumps(entry))

    # ----- the control script ----------------------------------------------------------------------------
    def _doubles(self, n: int, start: int = 0) -> list[float]:
        return [float(self.inputs.get(f"input_double_register_{i}", 0.0)) for i in range(start, start + n)]

    def handle_command(self) -> None:
        """One tick of ur-rtde's control-script handshake (ready=1 → command → done=2 → NO_CMD → ready)."""
        cmd = int(self.inputs.get("input_int_register_0", 0))
        if self.cmd_state == "ready" and cmd != NO_CMD:
            self.start_command(cmd)
        elif self.cmd_state == "done" and cmd == NO_CMD:
            self.cmd_state = "ready"
            self.outputs["output_int_register_0"] = 1
        elif self.cmd_state == "realtime":
            if cmd in REALTIME:
                self.update_servo(cmd)
            elif cmd == NO_CMD:
                self.cmd_state = "ready"
                self.outputs["output_int_register_0"] = 1
            else:
                self.start_command(cmd)
        elif self.cmd_state == "busy" and self.motion is None:
            self.cmd_state = "done"
            self.outputs["output_int_register_0"] = 2

    def start_command(self, cmd: int) -> None:
        if self.safety_mode == SAFETY_PROTECTIVE_STOP and cmd not in STOP_COMMANDS:
            self.log_command("refused:" + MOTION_COMMANDS.get(cmd, str(cmd)), self._doubles(8))
            self.cmd_state, self.outputs["output_int_register_0"] = "done", 2
            return
        if cmd == MOVEL:
            args = self._doubles(8)
            asynchronous = int(self.inputs.get("input_int_register_1", 0)) == 1
            self.log_command("moveL", [*args, float(asynchronous)])
            self.motion = {"kind": "linear", "target": np.array(args[:6]), "speed": args[6], "acc": args[7]}
            self.cmd_state = "done" if asynchronous else "busy"
            self.outputs["output_int_register_0"] = 2 if asynchronous else 0
        elif cmd in (SERVOL, SPEEDL):
            self.cmd_state = "realtime"
            self.outputs["output_int_register_0"] = 1
            self.update_servo(cmd)
        elif cmd in STOP_COMMANDS:
            self.log_command(STOP_COMMANDS[cmd], self._doubles(2))
            self.motion = None
            self.tcp_speed[:] = 0.0
            if cmd == STOP_SCRIPT:
                self.stop_script()
                return
            self.cmd_state, self.outputs["output_int_register_0"] = "done", 2
        else:
            self.log_command(MOTION_COMMANDS.get(cmd, f"unsupported:{cmd}"), self._doubles(8))
            self.cmd_state, self.outputs["output_int_register_0"] = "done", 2

    def update_servo(self, cmd: int) -> None:
        if cmd == SERVOL:
            args = self._doubles(11)
            if not self.command_log or self.command_log[-1]["command"] != "servoL" or \
                    self.command_log[-1]["args"][:6] != [float(a) for a in args[:6]]:
                self.log_command("servoL", args)
            self.motion = {"kind": "servo", "target": np.array(args[:6]), "time": max(args[8], 1e-3)}
        else:
            args = self._doubles(8)
            self.log_command("speedL", args)
            self.motion = {"kind": "speed", "velocity": np.array(args[:6])}

    # ----- motion ----------------------------------------------------------------------------------------
    def step_motion(self, dt: float) -> None:
        m = self.motion
        if m is None:
            self.tcp_speed[:] = 0.0
            return
        if m["kind"] == "speed":
            self.tcp = self.tcp + m["velocity"] * dt
            self.tcp_speed = m["velocity"].copy()
            return
        current = poses.from_rtde(self.tcp)
        target = poses.from_rtde(m["target"])
        delta = target[:3, 3] - current[:3, 3]
        dist = float(np.linalg.norm(delta))
        rot_left = poses.matrix_to_rotvec(current[:3, :3].T @ target[:3, :3])
        ang = float(np.linalg.norm(rot_left))
        if m["kind"] == "servo":
            frac = min(1.0, dt / m["time"])
        else:
            # constant-speed linear move; the rotation finishes with the translation
            step = max(m["speed"], 1e-6) * dt
            frac = 1.0 if dist <= step and ang <= max(step * 4.0, 1e-4) else min(1.0, step / max(dist, 1e-12))
            if dist < 1e-9:
                frac = min(1.0, 0.5 * dt / max(ang, 1e-12)) if ang > 1e-6 else 1.0
        new = current.copy()
        new[:3, 3] = current[:3, 3] + frac * delta
        new[:3, :3] = current[:3, :3] @ poses.rotvec_to_matrix(frac * rot_left)
        self.tcp_speed = np.concatenate([frac * delta / dt, frac * rot_left / dt])
        self.tcp = np.asarray(poses.to_rtde(new))
        if m["kind"] == "linear" and frac >= 1.0:
            self.tcp = m["target"].copy()
            self.motion = None

    def step_play(self) -> None:
        if self.play_deg > 0:
            self.play_R = poses.rotvec_to_matrix(np.deg2rad(self.play_deg) * self.rng.normal(size=3))

    def control_loop(self) -> None:
        period = 1.0 / self.rate_hz
        next_t = time.monotonic()
        ticks = 0
        while self.running:
            with self.lock:
                if self.script_running and not self.dropped:
                    self.handle_command()
                self.step_motion(period)
                # ur-rtde's getAsyncOperationProgress: negative when no asynchronous motion runs
                self.outputs["output_int_register_2"] = 0 if self.motion is not None else -1
                if ticks % max(1, int(self.rate_hz / 30)) == 0:
                    self.step_play()
            ticks += 1
            next_t += period
            time.sleep(max(0.0, next_t - time.monotonic()))

    # ----- faults ----------------------------------------------------------------------------------------
    def inject(self, fault: str) -> None:
        with self.lock:
            if fault == "stream_stop":
                self.stream_stopped = True
            elif fault == "stream_resume":
                self.stream_stopped = False
            elif fault == "protective_stop":
                self.safety_mode = SAFETY_PROTECTIVE_STOP
                self.safety_bits = SAFETY_BIT_PROTECTIVE_STOPPED
                self.motion = None
            elif fault == "drop":
                self.dropped = True
                for s in self.sockets:
                    try:
                        s.shutdown(socket.SHUT_RDWR)
                    except OSError:
                        pass
                    s.close()
            else:
                raise ValueError(f"unknown fault {fault!r} (stream_stop, stream_resume, protective_stop, drop)")

    # ----- the simulator process -------------------------------------------------------------------------
    def serve_forever(self, control) -> None:
        """Run until the parent says stop; ``control`` is the child end of a multiprocessing Pipe."""
        try:
            listeners = [(_listener(self.address, RTDE_PORT), self.serve_rtde),
                         (_listener(self.address, DASHBOARD_PORT), self.serve_dashboard),
                         (_listener(self.address, SCRIPT_PORT), self.serve_script)]
        except OSError as exc:      # say so at once rather than let the parent wait for "ready"
            control.send((f"cannot listen on {self.address}: {exc.strerror or exc}", None))
            return
        for lst, handler in listeners:
            self.sockets.append(lst)
            threading.Thread(target=self._accept_loop, args=(lst, handler), daemon=True).start()
        threading.Thread(target=self.control_loop, daemon=True).start()
        control.send(("ready", None))
        while self.running:
            if not control.poll(0.1):
                continue
            try:
                op, arg = control.recv()
            except EOFError:
                break
            try:
                control.send(("ok", self.request(op, arg)))
            except Exception as exc:  # report to the parent rather than die silently
                control.send(("error", f"{type(exc).__name__}: {exc}"))
        self.running = False

    def request(self, op: str, arg):
        if op == "stop":
            self.running = False
            return None
        if op == "inject":
            self.inject(arg)
            return None
        if op == "command_log":
            with self.lock:
                return list(self.command_log)
        if op == "true_pose":
            return self.true_pose()
        if op == "reported_pose":
            with self.lock:
                return self.tcp.tolist()
        if op == "set_pose":
            with self.lock:
                self.tcp = np.asarray(arg, dtype=np.float64)
                self.motion = None
            return None
        raise ValueError(f"unknown request {op!r}")


def _run(address: str, start_pose6, play_deg: float, seed: int, control) -> None:
    logging.basicConfig(level=logging.WARNING)
    ControllerCore(address, start_pose6, play_deg, seed).serve_forever(control)


class ControllerSim:
    """Handle to a controller simulator in its own process; use it as a context manager."""

    def __init__(self, address: str = "127.0.0.2", start_pose6=(0.0, -0.4, 1.0, np.pi, 0.0, 0.0),
                 play_deg: float = 0.0, seed: int = 0):
        self.address = check_loopback(address)
        self._args = (self.address, list(start_pose6), float(play_deg), int(seed))
        self._proc = None
        self._conn = None

    def start(self, timeout_s: float = 30.0) -> ControllerSim:
        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe()
        self._proc = ctx.Process(target=_run, args=(*self._args, child), daemon=True)
        self._proc.start()
        self._conn = parent
        if not parent.poll(timeout_s):
            self.stop()
            raise RuntimeError(f"controller simulator on {self.address} did not start within {timeout_s} s")
        status, _ = parent.recv()
        if status != "ready":
            self.stop()
            raise RuntimeError(f"controller simulator on {self.address} failed to start: {status}")
        return self

    def _request(self, op: str, arg=None, timeout_s: float = 5.0):
        if self._conn is None:
            raise RuntimeError("controller simulator is not running")
        self._conn.send((op, arg))
        if not self._conn.poll(timeout_s):
            raise RuntimeError(f"controller simulator did not answer {op!r}")
        status, value = self._conn.recv()
        if status == "error":
            raise RuntimeError(value)
        return value

    def inject(self, fault: str) -> None:
        self._request("inject", fault)

    def command_log(self) -> list[dict]:
        return self._request("command_log")

    def motion_commands(self) -> list[dict]:
        """Logged commands that move the arm (stops excluded)."""
        return [c for c in self.command_log() if c["command"] in MOTION_COMMANDS.values()]

    def true_pose(self) -> np.ndarray:
        return np.asarray(self._request("true_pose"))

    def reported_pose(self) -> np.ndarray:
        return poses.from_rtde(self._request("reported_pose"))

    def set_pose(self, world_T_hand) -> None:
        self._request("set_pose", poses.to_rtde(world_T_hand))

    def kill(self) -> None:
        """Terminate the process abruptly, as a crashed or unplugged controller would vanish."""
        if self._proc is not None:
            self._proc.kill()
            self._proc.join(5)

    def stop(self) -> None:
        if self._proc is None:
            return
        try:
            if self._proc.is_alive() and self._conn is not None:
                self._conn.send(("stop", None))
        except (OSError, BrokenPipeError):
            pass
        self._proc.join(3)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(3)
        self._proc = None
        self._conn = None

    def __enter__(self) -> ControllerSim:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
