"""The live session in Foxglove (``vtloc run --foxglove [HOST:PORT]``): the session's topics streamed
through the Foxglove SDK's WebSocket server while the log is written.

``LiveWriter`` wraps the session's ``LogWriter``: every call goes to the log first, exactly as without
it, and then to the ``LiveStream``, which sends the same vtloc messages (``log.codec``) to any connected
Foxglove: robot states and poses, the cameras and the GelSight at a decimated rate, and, polled from the
pipeline as records go by, each new estimate, the POE overlays and the mesh at the estimate. The channels
of the vtloc topics are advertised when the server starts, so a client subscribes before the first
estimate; calibrations and static transforms are sent again every few seconds for clients that join
late. A failure of the stream is logged once and ends the stream, never the session or the log.

The server listens on 127.0.0.1:8765 unless the user names another address: loopback only, since
anyone who reaches the port sees the cameras.
"""

from __future__ import annotations

import logging
import time

from vtloc.frontends.core.errors import ConfigError
from vtloc.frontends.core.records import CameraFrame, GelSightFrame, GelSightTruth
from vtloc.fusion.log import codec, estimates, topics
from vtloc.fusion.log.codec import Encoded, SchemaDef

log = logging.getLogger(__name__)

DEFAULT_HOST, DEFAULT_PORT = "127.0.0.1", 8765
CAMERA_HZ = 5.0              # images streamed per second and sensor (the log keeps them all)
MESH_PERIOD_S = 2.0          # the mesh (a large message) at the estimate at most this often
STATIC_PERIOD_S = 3.0        # calibrations and static transforms again, for clients that join late
LINGER_S = 0.5               # on close, time for the last messages to leave


def parse_address(text: str | None) -> tuple[str, int]:
    """``HOST:PORT``, ``HOST``, ``:PORT`` or ``[IPv6]:PORT`` → (host, port); None → the loopback default."""
    if not text:
        return DEFAULT_HOST, DEFAULT_PORT
    host, port = text, str(DEFAULT_PORT)
    if text.startswith("["):
        end = text.find("]")
        host, rest = text[1:end], text[end + 1:]
        port = rest[1:] if rest.startswith(":") else port
    elif text.count(":") == 1:
        host, port = text.split(":")
    host = host or DEFAULT_HOST
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(f"--foxglove {text!r}: expected HOST:PORT with a port in 1..65535")
    return host, int(port)


def _session_schemas(rig, color_encoding: str) -> dict[str, SchemaDef]:
    """The channels to advertise up front: every vtloc topic of a session with ``rig``."""
    from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    p = codec.proto_schema
    out = {topics.ROBOT_STATE: codec.ROBOT_STATE_SCHEMA, topics.ROBOT_POSE: p(PoseInFrame),
           topics.TF: p(FrameTransforms), topics.TF_STATIC: p(FrameTransforms),
           topics.gelsight_image(): p(RawImage), topics.gelsight_calibration(): p(CameraCalibration),
           topics.ESTIMATE_POSE: p(PoseInFrame), topics.ESTIMATE_DIAGNOSTICS: estimates.ESTIMATE_SCHEMA,
           topics.ESTIMATE_MESH: p(SceneUpdate)}
    for cam in rig.cameras:
        out[topics.camera_color(cam.name)] = p(CompressedImage if color_encoding == "jpeg" else RawImage)
        out[topics.camera_calibration(cam.name)] = p(CameraCalibration)
        out[topics.estimate_poe(cam.name)] = p(ImageAnnotations)
        if cam.has_depth:
            out[topics.camera_depth(cam.name)] = p(RawImage)
    return out


class LiveStream:
    """A Foxglove WebSocket server with the session's channels (see the module doc)."""

    def __init__(self, address: str | None, rig, pipeline, mesh=None, *, color_encoding: str = "jpeg",
                 jpeg_quality: int = 95, camera_hz: float = CAMERA_HZ):
        import foxglove

        self._fg = foxglove
        self.host, self.port = parse_address(address)
        self.rig, self.pipeline, self.mesh = rig, pipeline, mesh
        self.color_encoding, self.jpeg_quality = color_encoding, jpeg_quality
        self._camera_period_ns = round(1e9 / camera_hz)
        self._context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name="vtloc", host=self.host, port=self.port, context=self._context)
        except Exception as exc:  # the SDK raises its own error for a port in use or a bad host
            raise ConfigError(f"--foxglove {self.host}:{self.port}: cannot start the server: {exc}") from exc
        self.port = self.server.port
        self._channels: dict[str, object] = {}
        for topic, schema in _session_schemas(rig, color_encoding).items():
            self._channel(topic, schema)
        self._last_frame: dict[str, int] = {}
        self._steps = self._headings = 0
        self._last_mesh = self._last_static = -float("inf")
        self._stamp = 0
        self.failed = False
        self.sent = 0
        log.info("Foxglove: streaming the session on ws://%s:%d", self.host, self.port)

    def _channel(self, topic: str, schema: SchemaDef):
        channel = self._channels.get(topic)
        if channel is None:
            fg_schema = self._fg.Schema(name=schema.name, encoding=schema.encoding, data=schema.data) \
                if schema.name else None
            channel = self._fg.Channel(topic, schema=fg_schema, message_encoding=schema.message_encoding,
                                       context=self._context)
            self._channels[topic] = channel
        return channel

    def _send(self, encoded: list[Encoded], stamp_ns: int) -> None:
        for enc in encoded:
            self._channel(enc.topic, enc.schema).log(enc.data, log_time=int(stamp_ns))
            self.sent += 1

    def _guarded(self, what, *args) -> None:
        if self.failed:
            return
        try:
            what(*args)
        except Exception as exc:  # the stream is a view: it must never stop the session or its log
            self.failed = True
            log.warning("Foxglove stream stopped: %s: %s", type(exc).__name__, exc)

    # ------------------------------------------------------------ what goes out

    def record(self, record) -> None:
        self._guarded(self._record, record)

    def _record(self, record) -> None:
        stamp = int(record.stamp_ns)
        self._stamp = max(self._stamp, stamp)
        if time.monotonic() - self._last_static >= STATIC_PERIOD_S:
            self._last_static = time.monotonic()
            statics = [codec.encode_calibration(cam, stamp) for cam in self.rig.cameras]
            statics += [codec.encode_gel_calibration(self.rig, stamp), codec.encode_static_transforms(self.rig, stamp)]
            self._send(statics, stamp)
        if isinstance(record, (CameraFrame, GelSightFrame, GelSightTruth)):     # images: decimated
            key = f"{type(record).__name__}/{getattr(record, 'camera_id', getattr(record, 'sensor_id', ''))}"
            last = self._last_frame.get(key)
            if last is not None and stamp - last < self._camera_period_ns:
                self._pipeline_outputs()
                return
            self._last_frame[key] = stamp
        self._send(codec.encode_record(record, self.color_encoding, self.jpeg_quality), stamp)
        self._pipeline_outputs()

    def _pipeline_outputs(self) -> None:
        """The estimates and POE overlays the pipeline produced since the last call (it runs on its own
        thread; its lists only grow)."""
        steps, headings = self.pipeline.steps, self.pipeline.headings
        for step in steps[self._steps:len(steps)]:
            fused = step.estimates.get("fused") or next(iter(step.estimates.values()))
            if fused.constrained:
                self.estimate(step.stamp_ns, fused.world_T_obj, fused.cov,
                              {"mode": fused.mode, "solver": fused.solver, "constrained": True})
        self._steps = len(steps)
        n = len(headings)
        self._send([estimates.encode_poe(h.stamp1_ns, h.camera_id, h.poe_px) for h in headings[self._headings:n]
                    if h.valid], self._stamp)
        self._headings = n

    def estimate(self, stamp_ns: int, world_T_obj, cov, diagnostics: dict | None = None) -> None:
        self._guarded(self._estimate, stamp_ns, world_T_obj, cov, diagnostics)

    def _estimate(self, stamp_ns, world_T_obj, cov, diagnostics) -> None:
        self._send(estimates.encode_estimate(stamp_ns, world_T_obj, cov, diagnostics), stamp_ns)
        final = bool((diagnostics or {}).get("final"))
        if self.mesh is not None and (final or time.monotonic() - self._last_mesh >= MESH_PERIOD_S):
            self._last_mesh = time.monotonic()
            self._send([estimates.encode_mesh(stamp_ns, self.mesh.vertices, self.mesh.faces, world_T_obj)], stamp_ns)

    def close(self, linger_s: float = LINGER_S) -> None:
        if getattr(self, "server", None) is None:
            return
        time.sleep(linger_s if self.sent else 0.0)
        try:
            self.server.stop()
        except Exception as exc:  # stopping a server whose clients are gone must not mask the session's end
            log.debug("Foxglove server stop: %s", exc)
        self.server = None


class LiveWriter:
    """The session's log writer, with everything also streamed live (see the module doc)."""

    def __init__(self, writer, stream: LiveStream):
        self._writer, self.stream = writer, stream

    def write(self, record) -> None:
        self._writer.write(record)
        self.stream.record(record)

    def write_estimate(self, stamp_ns: int, world_T_obj, cov6x6, diagnostics: dict | None = None) -> None:
        self._writer.write_estimate(stamp_ns, world_T_obj, cov6x6, diagnostics)
        self.stream.estimate(stamp_ns, world_T_obj, cov6x6, diagnostics)

    def close(self) -> None:
        try:
            self._writer.close()
        finally:
            self.stream.close()

    def __getattr__(self, name):
        return getattr(self._writer, name)
