"""The three protocol servers of the UR controller simulator: RTDE, the dashboard and the script port.

A mixin for ``ControllerCore`` (``sim/ur_controller.py``), which owns the state they read and write:
``value(name)`` for RTDE outputs, ``inputs`` for the registers the client writes, and the script state.
Facts about what ur-rtde 1.6.5 sends and expects are in ``reference/ur_rtde_protocol.md``.
"""

from __future__ import annotations

import logging
import socket
import struct
import threading
import time

from vtloc.sim.ur import protocol as rp

log = logging.getLogger(__name__)


class ProtocolServers:
    """Serving RTDE (30004), the dashboard (29999) and the script port (30003) over accepted sockets."""
    # ----- RTDE ------------------------------------------------------------------------------------------
    def serve_rtde(self, conn: socket.socket) -> None:
        conn.settimeout(0.5)
        out_recipes: list[tuple[int, list[str], list[str]]] = []
        in_recipes: dict[int, tuple[list[str], list[str]]] = {}
        period = [1.0 / self.rate_hz]
        sending = threading.Event()
        send_lock = threading.Lock()

        def send(typ, payload=b""):
            with send_lock:
                conn.sendall(rp.pack(typ, payload))

        def stream():
            next_t = time.monotonic()
            while self.running and not self.dropped:
                if sending.is_set() and not self.stream_stopped:
                    for rid, names, types in out_recipes:
                        try:
                            fields = rp.encode_fields(types, [self.value(n) for n in names])
                            send(rp.DATA_PACKAGE, bytes([rid]) + fields)
                        except OSError:
                            return
                next_t += period[0]
                time.sleep(max(0.0, next_t - time.monotonic()))

        threading.Thread(target=stream, daemon=True).start()
        next_out_id, next_in_id = 1, 1   # the controller numbers output and input recipes separately
        while self.running and not self.dropped:
            try:
                pkg = rp.read_package(conn)
            except TimeoutError:
                continue
            except OSError:
                break
            if pkg is None:
                break
            typ, payload = pkg
            if typ == rp.REQUEST_PROTOCOL_VERSION:
                send(typ, b"\x01")
            elif typ == rp.GET_URCONTROL_VERSION:
                send(typ, struct.pack(">IIII", *rp.CONTROLLER_VERSION))
            elif typ == rp.SETUP_OUTPUTS:
                (freq,) = struct.unpack_from(">d", payload)
                names = rp.split_names(payload[8:])
                types = [rp.variable_type(n) for n in names]
                if freq > 0:
                    period[0] = 1.0 / min(freq, self.rate_hz)
                rid = next_out_id if "NOT_FOUND" not in types else 0
                next_out_id += 1
                if rid:
                    out_recipes.append((rid, names, types))
                send(typ, bytes([rid]) + ",".join(types).encode())
            elif typ == rp.SETUP_INPUTS:
                names = rp.split_names(payload)
                types = [rp.variable_type(n) for n in names]
                rid = next_in_id
                next_in_id += 1
                in_recipes[rid] = (names, types)
                send(typ, bytes([rid]) + ",".join(types).encode())
            elif typ == rp.START:
                sending.set()
                send(typ, b"\x01")
            elif typ == rp.PAUSE:
                sending.clear()
                send(typ, b"\x01")
            elif typ == rp.DATA_PACKAGE and payload and payload[0] in in_recipes:
                names, types = in_recipes[payload[0]]
                values = rp.decode_fields(types, payload[1:])
                with self.lock:
                    self.inputs.update(zip(names, values))
            elif typ == rp.TEXT_MESSAGE:
                log.info("RTDE text message: %r", payload)
        sending.clear()
        conn.close()

    # ----- dashboard -------------------------------------------------------------------------------------
    def dashboard_reply(self, line: str) -> str:
        cmd = line.strip()
        low = cmd.lower()
        replies = {
            "polyscopeversion": "URSoftware 5.11.0.108249 (Feb 01 2021)",
            "get serial number": "20205500000",
            "is in remote control": "true",
            "robotmode": "Robotmode: RUNNING",
            "get robot model": "UR5",
            "power on": "Powering on",
            "brake release": "Brake releasing",
            "close popup": "closing popup",
            "close safety popup": "closing safety popup",
            "isprogramsaved": "true",
        }
        if low in replies:
            return replies[low]
        if low == "safetystatus" or low == "safetymode":
            prot = self.safety_mode == rp.SAFETY_PROTECTIVE_STOP
            return "Safetystatus: PROTECTIVE_STOP" if prot else "Safetystatus: NORMAL"
        if low == "programstate":
            return "PLAYING rtde_control" if self.script_running else "STOPPED <unnamed>"
        if low == "running":
            return f"Program running: {str(self.script_running).lower()}"
        if low == "stop":
            self.stop_script()
            return "Stopped"
        if low == "unlock protective stop":
            with self.lock:
                self.safety_mode, self.safety_bits = rp.SAFETY_NORMAL, rp.SAFETY_BIT_NORMAL
            return "Protective stop releasing"
        return f"could not understand: '{cmd}'"

    def serve_dashboard(self, conn: socket.socket) -> None:
        conn.settimeout(0.5)
        conn.sendall(b"Connected: Universal Robots Dashboard Server\n")
        buf = b""
        while self.running and not self.dropped:
            try:
                chunk = conn.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                break
            if not chunk:
                break
            buf += chunk
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                reply = self.dashboard_reply(line.decode(errors="replace"))
                conn.sendall(reply.encode() + b"\n")
        conn.close()

    # ----- script port -----------------------------------------------------------------------------------
    def serve_script(self, conn: socket.socket) -> None:
        conn.settimeout(0.3)
        text = b""
        while self.running and not self.dropped:
            try:
                chunk = conn.recv(65536)
            except TimeoutError:
                if text:
                    break
                continue
            except OSError:
                break
            if not chunk:
                break
            text += chunk
        conn.close()
        program = text.decode(errors="replace")
        if program.lstrip().startswith("def ") or "\ndef " in program:
            log.info("script uploaded (%d bytes); running it", len(program))
            self.start_script()
        elif program.strip():
            log.info("script port text ignored: %r", program[:80])

    def start_script(self) -> None:
        with self.lock:
            self.script_running = True
            self.runtime_state = rp.RUNTIME_PLAYING
            self.cmd_state = "ready"
            self.outputs["output_int_register_0"] = 1

    def stop_script(self) -> None:
        with self.lock:
            self.script_running = False
            self.runtime_state = rp.RUNTIME_STOPPED
            self.motion = None
            self.tcp_speed[:] = 0.0
            self.outputs["output_int_register_0"] = 0
            self.cmd_state = "idle"

    # ----- servers ---------------------------------------------------------------------------------------
    def _accept_loop(self, listener: socket.socket, handler) -> None:
        while self.running and not self.dropped:
            try:
                conn, _ = listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            self.sockets.append(conn)
            threading.Thread(target=handler, args=(conn,), daemon=True).start()
        listener.close()
