"""The UR driver: ur-rtde in, RobotState records out, safe motion commands.

This is the only module that imports ``rtde_*``. Pose conversion goes through ``frontends.poses`` alone.
ur-rtde keeps returning the last values after its receive thread dies, so the driver watches the
controller timestamp itself and raises ``ConnectionLostError`` when it stops advancing.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from vtloc.frontends.core import poses
from vtloc.frontends.core.errors import ConnectionLostError, ProtectiveStopError, RobotError
from vtloc.frontends.core.records import RobotState
from vtloc.frontends.core.rig import SafetyConfig
from vtloc.fusion.robot import safety

log = logging.getLogger(__name__)

# How long the way out may wait for one ur-rtde call: on a dead socket stopL and disconnect can block
# (the client waits for an answer that never comes), and the session must still end within seconds.
SHUTDOWN_CALL_TIMEOUT_S = 1.0
# An asynchronous moveL returns once the controller's script acknowledges it (milliseconds); one that has
# not returned after this long is waiting on a controller that is gone.
COMMAND_TIMEOUT_S = 2.0


def _call_within(call, what: str, timeout_s: float | None):
    """``call()`` on a daemon thread, waited for at most ``timeout_s`` (None: until it returns):
    (finished, result, exception)."""
    out: dict = {}

    def target():
        try:
            out["result"] = call()
        except Exception as exc:
            out["error"] = exc

    worker = threading.Thread(target=target, name=f"vtloc-{what.split()[0]}", daemon=True)
    worker.start()
    worker.join(timeout_s)
    return not worker.is_alive(), out.get("result"), out.get("error")


def _bounded(call, what: str, timeout_s: float = SHUTDOWN_CALL_TIMEOUT_S) -> bool:
    """Run ``call()`` on a daemon thread and wait at most ``timeout_s``; log, never raise. True if it
    returned in time."""
    done, _, error = _call_within(call, what, timeout_s)
    if error is not None:
        log.info("%s failed: %s", what, error)
    if not done:
        log.info("%s did not return within %.1f s (connection lost?); going on without it", what, timeout_s)
    return done


def _bounded_together(calls: dict, timeout_s: float) -> None:
    """Run each ``what -> call`` on its own daemon thread; wait for all of them ``timeout_s`` in total."""
    threads = []
    for what, call in calls.items():
        t = threading.Thread(target=lambda c=call, w=what: _bounded(c, w, timeout_s), name="vtloc-close",
                             daemon=True)
        t.start()
        threads.append(t)
    deadline = time.monotonic() + timeout_s
    for t in threads:
        t.join(max(0.0, deadline - time.monotonic()) + 0.05)

RECEIVE_VARIABLES = ["timestamp", "actual_TCP_pose", "actual_q", "actual_TCP_force", "safety_status_bits",
                     "runtime_state"]
SIM_TRUTH_REGISTERS = list(range(12, 18))   # the controller simulator's true-pose feed (sim/ur_controller.py)
PROTECTIVE_STOP_BIT = 1 << 2
EMERGENCY_STOP_BITS = (1 << 7) | (1 << 8)


class RobotDriver:
    """Reads robot states and sends checked motion commands; ``dry_run`` never commands anything."""

    def __init__(self, host: str, limits: SafetyConfig, *, dry_run: bool = False, frequency_hz: float = 125.0,
                 stale_after_s: float = 0.5, sim_truth: bool = False):
        import rtde_receive  # optional at import time: only the online session needs the client

        self.host = host
        self.limits = limits
        self.dry_run = dry_run
        self.stale_after_s = stale_after_s
        self.sim_truth = sim_truth
        variables = RECEIVE_VARIABLES + ([f"output_double_register_{i}" for i in SIM_TRUTH_REGISTERS]
                                         if sim_truth else [])
        try:
            self._recv = rtde_receive.RTDEReceiveInterface(host, frequency_hz, variables)
        except RuntimeError as exc:
            raise ConnectionLostError(f"cannot connect to the robot at {host}: {exc}") from exc
        self._ctrl = None
        if not dry_run:
            import rtde_control

            try:
                self._ctrl = rtde_control.RTDEControlInterface(host)
            except RuntimeError as exc:
                self._recv.disconnect()
                raise ConnectionLostError(f"cannot open robot control at {host}: {exc}") from exc
        self._last_stamp = None
        self._last_change = time.monotonic()
        self._stopped = False        # stopL went out and returned since the last motion command
        self._unresponsive = False   # the controller stopped answering: the way out waits for it no longer

    # ----- reading ---------------------------------------------------------------------------------------
    def check_connection(self) -> None:
        """Raise if the stream is stale, the connection is gone or the controller is protective-stopped."""
        try:
            self._check_connection()
        except ConnectionLostError:
            self._unresponsive = True
            raise

    def _check_connection(self) -> None:
        if not self._recv.isConnected():
            raise ConnectionLostError(f"lost the RTDE connection to the robot at {self.host}")
        stamp = self._recv.getTimestamp()
        now = time.monotonic()
        if stamp != self._last_stamp:
            self._last_stamp, self._last_change = stamp, now
        elif now - self._last_change > self.stale_after_s:
            raise ConnectionLostError(
                f"robot data from {self.host} is stale: controller time stuck at {stamp:.3f} s for "
                f"{now - self._last_change:.2f} s"
            )
        bits = int(self._recv.getSafetyStatusBits())
        if bits & PROTECTIVE_STOP_BIT:
            raise ProtectiveStopError(f"the robot at {self.host} reports a protective stop (safety bits {bits:#x})")
        if bits & EMERGENCY_STOP_BITS:
            raise ProtectiveStopError(f"the robot at {self.host} reports an emergency stop (safety bits {bits:#x})")

    def read_state(self) -> RobotState:
        """The current FK pose and joints, stamped on arrival with the host clock (ns)."""
        self.check_connection()
        stamp_ns = time.time_ns()
        pose6 = self._recv.getActualTCPPose()
        q = self._recv.getActualQ()
        return RobotState(stamp_ns, poses.from_rtde(pose6), np.asarray(q, dtype=np.float64))

    def read_sim_truth(self) -> np.ndarray:
        """The controller simulator's true hand pose (with play); only against the simulator."""
        if not self.sim_truth:
            raise RobotError("read_sim_truth needs a driver opened with sim_truth=True")
        return poses.from_rtde([self._recv.getOutputDoubleRegister(i) for i in SIM_TRUTH_REGISTERS])

    def tcp_force(self) -> np.ndarray:
        return np.asarray(self._recv.getActualTCPForce(), dtype=np.float64)

    # ----- commanding ------------------------------------------------------------------------------------
    def _control(self):
        if self._ctrl is None:
            raise RobotError("no motion commands in a dry run")
        if not self._ctrl.isConnected():
            raise ConnectionLostError(f"lost the control connection to the robot at {self.host}")
        return self._ctrl

    def move_linear(self, world_T_hand: np.ndarray, speed_mps: float, accel_mps2: float,
                    asynchronous: bool = True) -> None:
        """moveL to a checked target; nothing is sent when a limit is broken, or in a dry run."""
        safety.check_target(world_T_hand, self.limits)
        safety.check_motion(speed_mps, accel_mps2, self.limits)
        self.check_connection()
        if self.dry_run:
            log.debug("dry run: moveL to %s not sent", poses.to_rtde(world_T_hand))
            return
        ctrl, target = self._control(), poses.to_rtde(world_T_hand)
        self._stopped = False
        # a blocking moveL lasts the whole motion: only the asynchronous one is held to the timeout
        done, accepted, error = _call_within(lambda: ctrl.moveL(target, speed_mps, accel_mps2, asynchronous),
                                             f"moveL to {self.host}", COMMAND_TIMEOUT_S if asynchronous else None)
        if not done:
            self._unresponsive = True
            raise ConnectionLostError(f"lost the robot at {self.host}: moveL did not return within "
                                      f"{COMMAND_TIMEOUT_S:.0f} s")
        if error is not None:
            raise error
        if not accepted:
            raise RobotError(f"the robot at {self.host} refused moveL")

    def servo(self, world_T_hand: np.ndarray, speed_mps: float, accel_mps2: float, time_s: float,
              lookahead_s: float = 0.1, gain: float = 300.0) -> None:
        """servoL toward a checked target (realtime: call at the control rate)."""
        safety.check_target(world_T_hand, self.limits)
        safety.check_motion(speed_mps, accel_mps2, self.limits)
        self.check_connection()
        if self.dry_run:
            return
        self._stopped = False
        self._control().servoL(poses.to_rtde(world_T_hand), speed_mps, accel_mps2, time_s, lookahead_s, gain)

    def is_moving(self) -> bool:
        if self._ctrl is None:
            return False
        progress = self._ctrl.getAsyncOperationProgress()
        return progress >= 0

    def stop(self, decel_mps2: float = 1.0) -> None:
        """stopL, best effort: called on every way out, so it never raises. Sent even to a controller that
        stopped answering (it may be back), but waited for at most ``SHUTDOWN_CALL_TIMEOUT_S``."""
        ctrl = self._ctrl
        if ctrl is None:
            return

        def stop_l():
            if ctrl.isConnected():
                ctrl.stopL(decel_mps2)

        done = _bounded(stop_l, f"stopL to {self.host}")
        self._stopped = done
        self._unresponsive = self._unresponsive or not done

    def close(self) -> None:
        """Stop (unless stopL was just sent) and disconnect. After a lost or frozen controller the
        disconnects run side by side and are given up on after ``SHUTDOWN_CALL_TIMEOUT_S`` in total."""
        if not self._stopped and not self._unresponsive:
            self.stop()
        calls = {f"disconnect {name} from {self.host}": iface.disconnect
                 for name, iface in (("control", self._ctrl), ("receive", self._recv)) if iface is not None}
        if self._unresponsive:
            _bounded_together(calls, SHUTDOWN_CALL_TIMEOUT_S / 2)
        else:
            for what, call in calls.items():
                _bounded(call, what)
        self._ctrl = None

    def __enter__(self) -> RobotDriver:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
