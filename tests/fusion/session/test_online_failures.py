"""Every way out of `vtloc run` against the controller simulator, through the real ur-rtde client.

SIGINT, SIGTERM, a controller killed outright, a controller frozen (SIGSTOP) and a protective stop each end
the run within seconds with its documented exit code and one line on stderr (no stack dump, none of
ur-rtde's own messages), stopL sent where the controller can take it, and the log readable, marked
partial with the cause.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from vtloc.frontends.core.poses import to_rtde, vertical_hand_pose
from vtloc.frontends.core.rig import load_rig
from vtloc.fusion.log.reader import LogReader
from vtloc.sim.ur.controller import ControllerSim
from vtloc.sim.world.scenario import load_scenario
from vtloc.sim.world.world import SimWorld

pytest.importorskip("rtde_control")
pytestmark = [pytest.mark.reliability, pytest.mark.slow]

VTLOC = [sys.executable, "-m", "vtloc.fusion.cli.main"]
APPROACH_M = 0.25
# (exit code, the start of the one line, what the line names: any of these); stopL: whether the controller
# can take it. A frozen controller is caught by whichever comes first: the stale stream or a moveL that does
# not return (which one depends on where in the loop the freeze lands)
FAULTS = {
    "sigint": (130, "vtloc: interrupted by SIGINT", ("SIGINT",), True),
    "sigterm": (143, "vtloc: interrupted by SIGTERM", ("SIGTERM",), True),
    "controller_killed": (1, "vtloc: error: ", ("lost",), False),
    "controller_frozen": (1, "vtloc: error: ", ("stale", "did not return within"), False),
    "protective_stop": (1, "vtloc: error: ", ("protective stop",), False),   # ur-rtde declines stopL then
}


def _start_pose():
    world = SimWorld(load_scenario("paper"), load_rig(), "box_cutter", seed=0, render_cameras=False)
    return to_rtde(vertical_hand_pose(world.initial_goal + np.array([0.0, 0.0, APPROACH_M])))


@pytest.mark.parametrize("fault", list(FAULTS))
def test_every_way_out_of_vtloc_run(fault, tmp_path):
    code, head, cause, stopl = FAULTS[fault]
    out = tmp_path / "run.mcap"
    sim = ControllerSim(f"127.0.4.{10 + list(FAULTS).index(fault)}", start_pose6=_start_pose(), play_deg=0.1,
                        seed=2).start()
    frozen = False
    try:
        proc = subprocess.Popen([*VTLOC, "run", "--robot", sim.address, "--cameras", "sim", "--waypoints", "6",
                                 "--approach-height", str(APPROACH_M), "--out", str(out)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 300
        while not sim.motion_commands() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
        if not sim.motion_commands():
            proc.kill()
            pytest.fail(f"the run never started moving: {proc.communicate()[1][-2000:]}")
        time.sleep(1.0)
        t0 = time.monotonic()
        if fault == "sigint":
            proc.send_signal(signal.SIGINT)
        elif fault == "sigterm":
            proc.send_signal(signal.SIGTERM)
        elif fault == "controller_killed":
            sim.kill()
        elif fault == "controller_frozen":
            os.kill(sim._proc.pid, signal.SIGSTOP)
            frozen = True
        else:
            sim.inject("protective_stop")
        try:
            _, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
        elapsed = time.monotonic() - t0
        if frozen:
            os.kill(sim._proc.pid, signal.SIGCONT)
            frozen = False
        commands = [] if fault in ("controller_killed", "controller_frozen") else \
            [c["command"] for c in sim.command_log()]
    finally:
        if frozen:
            os.kill(sim._proc.pid, signal.SIGCONT)
        sim.stop()
    print(f"{fault}: exit {proc.returncode} in {elapsed:.2f} s: {err.strip()!r}")
    assert proc.returncode == code, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(head) and any(c in lines[0] for c in cause), err
    # 3 s from the fault to the end on an idle machine; the bound allows for a loaded one (measured: 1.5-2.5 s)
    assert elapsed < 3.0 + 2.0, elapsed
    if stopl:
        assert "stopL" in commands, commands
    reader = LogReader(out)
    assert reader.complete and not reader.problems and reader.message_count > 0
    assert any(c in reader.partial["reason"] for c in cause), reader.partial
