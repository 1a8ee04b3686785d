"""``vtloc run --cameras sim --foxglove``: a WebSocket client on loopback receives the session live.

The run goes through the real ur-rtde client against the controller simulator, as ``test_robot`` does;
the client speaks the Foxglove WebSocket protocol (advertise, subscribe, binary message frames) and must
receive the estimate topic while the log is written as without the stream. The estimates, POE overlays
and mesh that the stream takes from the pipeline during a session are checked on the stream itself.
"""

from __future__ import annotations

import json
import socket
import struct
import subprocess
import sys
import time

import numpy as np
import pytest

from vtloc.frontends.core.poses import to_rtde, vertical_hand_pose
from vtloc.frontends.core.rig import load_rig
from vtloc.fusion.log.reader import LogReader

pytest.importorskip("rtde_control")
websockets = pytest.importorskip("websockets.sync.client")

VTLOC = [sys.executable, "-m", "vtloc.fusion.cli.main"]
ESTIMATE_TOPICS = {"/estimate/world_T_obj", "/estimate/diagnostics"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listen(port: int, proc: subprocess.Popen, deadline_s: float) -> tuple[dict[str, int], dict[str, bytes]]:
    """Connect (retrying while the run starts), subscribe to every channel advertised, and collect
    messages until an estimate came and the server closes, or the deadline. Returns the message count
    and the last payload per topic."""
    from websockets.exceptions import ConnectionClosed

    deadline = time.monotonic() + deadline_s
    ws = None
    while ws is None and time.monotonic() < deadline and proc.poll() is None:
        try:
            ws = websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"],
                                    open_timeout=5, max_size=None)   # images are larger than 1 MiB
        except OSError:
            time.sleep(0.5)
    assert ws is not None, "could not connect to the session's Foxglove server"
    topics, counts, last = {}, {}, {}
    with ws:
        while time.monotonic() < deadline:
            try:
                msg = ws.recv(timeout=5)
            except TimeoutError:
                if proc.poll() is not None:
                    break
                continue
            except ConnectionClosed:
                break
            if isinstance(msg, str):
                op = json.loads(msg)
                if op.get("op") == "advertise":
                    subs = []
                    for ch in op["channels"]:
                        topics[ch["id"]] = ch["topic"]
                        subs.append({"id": ch["id"], "channelId": ch["id"]})
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif msg[0] == 1:                      # message data: opcode, subscription id, log time, payload
                sub_id, _log_time = struct.unpack_from("<IQ", msg, 1)
                topic = topics.get(sub_id, "?")
                counts[topic] = counts.get(topic, 0) + 1
                last[topic] = bytes(msg[13:])
    return counts, last


def test_a_websocket_client_receives_the_estimate_live(tmp_path):
    from vtloc.sim.ur.controller import ControllerSim
    from vtloc.sim.world.scenario import load_scenario
    from vtloc.sim.world.world import SimWorld

    world = SimWorld(load_scenario("paper"), load_rig(), "box_cutter", seed=0, render_cameras=False)
    start = to_rtde(vertical_hand_pose(world.initial_goal + np.array([0.0, 0.0, 0.2])))
    out, port = tmp_path / "live.mcap", free_port()
    with ControllerSim("127.0.1.251", start_pose6=start, play_deg=0.1, seed=2) as sim:
        # a dry run (no motion) is enough to carry the session's topics and its final estimate
        proc = subprocess.Popen([*VTLOC, "run", "--robot", sim.address, "--cameras", "sim", "--waypoints", "3",
                                 "--approach-height", "0.2", "--out", str(out), "--foxglove", f"127.0.0.1:{port}",
                                 "--dry-run"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            counts, last = listen(port, proc, deadline_s=600)
            _stdout, stderr = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert proc.returncode == 0, stderr[-3000:]
    assert f"ws://127.0.0.1:{port}" in stderr
    assert ESTIMATE_TOPICS & set(counts), counts
    assert counts.get("/robot/state", 0) > 0 and counts.get("/cam/rgbd/color", 0) > 0, counts
    diag = json.loads(last["/estimate/diagnostics"])
    assert set(diag["stamp"]) == {"sec", "nsec"} and len(diag["world_T_obj"]) == 16
    with LogReader(out) as log:                    # the log is written as it is without the stream
        assert log.complete and {"/robot/state", "/cam/rgbd/color", "/estimate/diagnostics"} <= set(log.topics())
        frames = log.topic_info()["/cam/rgbd/color"].messages
    assert counts["/cam/rgbd/color"] <= frames       # the stream's cameras are decimated, the log's are not
    print(f"live: {sum(counts.values())} messages received, {counts.get('/estimate/diagnostics', 0)} estimates; "
          f"log: {frames} rgbd frames")


def test_the_stream_sends_the_pipelines_new_estimates_overlays_and_mesh():
    from types import SimpleNamespace as NS

    from vtloc.frontends.core.measurements import Heading
    from vtloc.frontends.core.records import CameraFrame, RobotState
    from vtloc.frontends.objects.library import load_object
    from vtloc.fusion.session.live import LiveStream

    rig = load_rig()
    pipeline = NS(steps=[], headings=[])
    port = free_port()
    stream = LiveStream(f"127.0.0.1:{port}", rig, pipeline, load_object("box_cutter").visual_mesh)
    proc = NS(poll=lambda: None)
    result: dict = {}

    import threading

    listener = threading.Thread(target=lambda: result.update(zip(("counts", "last"), listen(port, proc, 20))))
    listener.start()
    time.sleep(1.5)                                       # connected and subscribed
    stamp = 1_767_225_600_000_000_000
    estimate = NS(world_T_obj=np.eye(4), cov=np.eye(6) * 1e-6, constrained=True, mode="fused", solver="isam2")
    cam = rig.cameras[0]
    for k in range(12):                                   # 12 frames at 30 Hz: 2 of them go out at 5 Hz
        if k == 4:
            pipeline.steps.append(NS(stamp_ns=stamp, estimates={"fused": estimate}))
            pipeline.headings.append(Heading(stamp, stamp + 1, cam.name, np.array([320.0, 240.0]), np.eye(2),
                                             True, "improved"))
        t = stamp + k * 33_333_333
        stream.record(RobotState(t, np.eye(4)))
        stream.record(CameraFrame(t, cam.name, np.zeros((cam.height, cam.width, 3), np.uint8)))
    stream.close()
    listener.join()
    counts = result["counts"]
    assert counts["/estimate/world_T_obj"] == counts["/estimate/diagnostics"] == 1
    assert counts[f"/estimate/poe/{cam.name}"] == 1 and counts["/estimate/mesh"] == 1
    assert counts["/robot/state"] == 12 and counts[f"/cam/{cam.name}/color"] == 2, counts
    assert not stream.failed
