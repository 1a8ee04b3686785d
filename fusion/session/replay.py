"""Replay: the pipeline on a recorded log, with the estimates written into a copy of it.

``replay_log(log, out)`` reads the log once on a background thread; each message is copied into ``out``
as it is read and decoded into a record for the pipeline (``log.prefetch``), and the POE headings are
scheduled on that thread and computed ahead on workers (``pipeline.headings``). The estimates (object
pose and covariance per update, POE overlays, the mesh at the final estimate) are written beside the
inputs, for Foxglove. The estimator and pipeline settings come from the log's ``vtloc_session``
metadata when a fused session wrote it (so a replay reproduces the live run), else from the ``replay``
session profile (``configs/session/replay.yaml``); a damaged entry is reported and the profile's used.

The output never replaces the input (``LogWriter``'s ``inputs``) and appears at ``out`` only when finished.
A replay stopped by SIGINT or SIGTERM (``errors.Interrupted``) finishes what it copied, marks it partial
(``vtloc_partial``: the reason and how much of the input it holds) and raises ``Interrupted`` again.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

from vtloc.frontends.core.errors import Interrupted
from vtloc.frontends.core.rig import RigConfig, load_rig
from vtloc.frontends.objects.library import load_object
from vtloc.fusion.estimator.estimator import MODES, Estimate
from vtloc.fusion.eval.metrics import score_estimates
from vtloc.fusion.log.prefetch import Prefetch
from vtloc.fusion.log.source import open_log
from vtloc.fusion.log.writer import LogWriter
from vtloc.fusion.pipeline.headings import HeadingsAhead
from vtloc.fusion.pipeline.pipeline import Pipeline
from vtloc.fusion.pipeline.settings import PipelineSettings
from vtloc.fusion.session.logged_settings import settings_from
from vtloc.fusion.session.recording import RecordingSink, estimate_json

log = logging.getLogger(__name__)

# The output copies every input message, so its compression is a large share of the replay's CPU: on the
# 10.9 s bench log (338 MB of messages) zstd took 1.17 s for 164 MB, lz4 0.43 s for 205 MB.
COMPRESSIONS = ("lz4", "zstd", "none")
DEFAULT_COMPRESSION = "lz4"
# records read ahead of the pipeline: 13.4 s on the 10.9 s bench log, 14.4 s at 64 (RSS 585 vs 510 MB)
PREFETCH_RECORDS = 256


@dataclass
class ReplayResult:
    """What a replay produced: the final estimate per mode, the errors where the log holds truth, and
    what the run saw (``diagnostics``) and spent (seconds)."""

    log: str
    out: str
    object: str
    batch: bool
    final: dict[str, Estimate]
    diagnostics: dict
    scores: dict | None
    wall_s: float
    copy_inputs_s: float
    wait_inputs_s: float
    headings_ahead: dict | None
    log_duration_s: float | None
    calibration: dict | None = None       # the fused estimator's self-calibration, with 1σ

    def rig_snippet(self) -> str:
        """The self-calibrated numbers as rig-file YAML (``hand_T_cam``/``hand_T_gel`` and the
        ``calibration_uncertainty`` entries), ready to paste into the rig."""
        return calibration_yaml(self.calibration)

    @property
    def fused(self) -> Estimate:
        return self.final["fused"]

    def to_json(self) -> dict:
        """The ``--json`` content: the fused estimate, every mode's, the diagnostics and the errors."""
        out = {"log": self.log, "out": self.out, "object": self.object, "batch": self.batch,
               **estimate_json(self.fused), "modes": {m: estimate_json(e) for m, e in self.final.items()},
               "diagnostics": self.diagnostics, "wall_s": self.wall_s, "copy_inputs_s": self.copy_inputs_s,
               "wait_inputs_s": self.wait_inputs_s, "headings_ahead": self.headings_ahead,
               "log_duration_s": self.log_duration_s, "calibration": self.calibration}
        if self.scores:
            fw = self.scores["modes"]["fused"]["world"]
            out.update(trans_mm=fw["trans_mm"], rot_deg=fw["rot_deg"], scores=self.scores)
        return out


def _object_name(metadata: dict, override: str | None) -> str:
    if override:
        return override
    return (metadata.get("object", {}).get("path") or metadata.get("object", {}).get("name")
            or metadata.get("sim", {}).get("object") or "box_cutter")


def replay_log(log_path: str | Path, out: str | Path, *, batch: bool = False, object_name: str | None = None,
               progress: bool = False, settings: PipelineSettings | None = None,
               modes: tuple[str, ...] | None = None, heading_workers: int | None = None,
               compression: str = DEFAULT_COMPRESSION, topic_map=None,
               ros2_out: str | Path | None = None, rig: RigConfig | None = None,
               overwrite: bool = True) -> ReplayResult:
    """Replay a log (or a ROS 2 bag, read through ``topic_map``) through the pipeline into ``out``.

    ``settings`` overrides the pipeline settings the log's metadata names; ``modes`` (default: all, and it
    must hold ``fused``) picks the estimators to run; ``heading_workers`` the POE threads
    (``headings.default_workers`` when None); ``compression`` that of ``out``'s chunks; ``ros2_out`` a new
    folder for the estimates as a ROS 2 bag too (``log.ros2.export``); ``rig`` replaces the rig the log
    records (a recalibrated one, to re-run old logs); ``overwrite=False`` refuses an existing ``out``.
    """
    t0 = time.perf_counter()
    if ros2_out is not None:
        from vtloc.fusion.log.ros2.export import check_ros2_out, export_estimates

        check_ros2_out(ros2_out)
    log_problems: list[str] = []
    with open_log(log_path, topic_map) as reader:
        reader.require(())          # a bag without a required input is refused before OUT is made
        metadata = reader.metadata
        rig = rig or reader.rig or load_rig()
        model = load_object(_object_name(metadata, object_name))
        est_cfg, logged = settings_from(metadata, log_problems)
        for problem in log_problems:
            log.warning("%s: %s", log_path, problem)
        settings = settings or logged
        ahead = HeadingsAhead(rig, settings.heading_every_m, heading_workers) if settings.poe else None
        pipeline = Pipeline(rig, model, est_cfg, modes=modes or MODES, settings=settings, batch=batch,
                            headings_ahead=ahead)
        first = last = None
        consumed = 0
        inputs = (log_path, getattr(model, "source_path", None))
        with LogWriter(out, rig=rig, compression=compression, inputs=inputs, overwrite=overwrite) as writer:
            # One pass over the input, on a background thread: each message is copied into the output as
            # it is read, and decoded into a record for the pipeline (see ``prefetch``).
            copy = writer.copier(reader)
            sink = RecordingSink(pipeline, None)
            sink.writer = _EstimateOnly(writer)
            # The headings are scheduled on that thread too and computed on a worker (``headings``).
            source = reader.records(tee=copy)
            waited = _Waited(Prefetch(ahead.watch(source) if ahead else source, PREFETCH_RECORDS,
                                      name="vtloc-replay-read"))
            try:
                with waited.source:
                    for record in _progress(waited, progress):
                        first = record.stamp_ns if first is None else first
                        last = record.stamp_ns
                        sink(record)
                        consumed += 1
            except Interrupted as stop:
                raise _stopped_partial(writer, reader, stop, first, last, consumed) from None
            finally:
                if ahead is not None:
                    ahead.close()
            final = pipeline.finish()
            if pipeline.steps:
                sink.on_step(pipeline.steps[-1])
                stamp = pipeline.steps[-1].stamp_ns + 1
                fused = final.get("fused")
                writer.write_estimate(stamp, fused.world_T_obj, fused.cov, {"final": True, "batch": batch})
                writer.write_mesh(stamp, model.visual_mesh.vertices, model.visual_mesh.faces, fused.world_T_obj)
        skipped = dict(getattr(reader, "skipped", {}) or {})
        problems = list(getattr(reader, "problems", []) or [])     # truncation, damaged chunks
    if ros2_out is not None:
        export_estimates(out, ros2_out, model.visual_mesh, final["fused"].predicted_contact_obj)
    wall = time.perf_counter() - t0
    scores = score_estimates(final, pipeline.estimators, sink.truth, rig.hand_T_gel_matrix(),
                             model.config.symmetry, gel_distance_m=rig.gelsight.gel_distance_m)
    diagnostics = pipeline.diagnostics()
    diagnostics["reader_skipped"] = skipped
    diagnostics["log_problems"] = log_problems
    diagnostics["reader_problems"] = problems
    diagnostics["missing"] = missing_inputs(diagnostics)
    ahead_info = None if ahead is None else {"computed": len(ahead.worker_ms), "missed": ahead.missed,
                                             "workers": ahead.workers,
                                             "worker_ms_total": float(sum(ahead.worker_ms))}
    fused_est = pipeline.estimators.get("fused")
    return ReplayResult(str(log_path), str(out), model.config.name, batch, final, diagnostics, scores or None,
                        wall, copy.seconds, waited.seconds, ahead_info,
                        None if first is None else (last - first) / 1e9,
                        fused_est.calibration() if fused_est is not None else None)


def calibration_yaml(calibration: dict | None) -> str:
    """Rig-file YAML of a self-calibration: each camera's ``hand_T_cam`` and the gel's ``hand_T_gel``, and
    their ``calibration_uncertainty`` entries (latency and σ)."""
    if not calibration:
        return ""

    def pose(entry) -> str:
        t = ", ".join(f"{v:.6f}" for v in entry["translation_m"])
        r = ", ".join(f"{v:.4f}" for v in entry["rpy_deg"])
        return f"{{ translation_m: [{t}], rpy_deg: [{r}] }}"

    lines = ["# self-calibrated by vtloc replay: paste into your rig file", "cameras:"]
    for name, e in calibration.get("cameras", {}).items():
        lines += [f"  - name: {name}", f"    hand_T_cam: {pose(e)}"]
    if "gelsight" in calibration:
        lines += ["gelsight:", f"  hand_T_gel: {pose(calibration['gelsight'])}"]
    lines += ["calibration_uncertainty:", "  cameras:"]
    for name, e in calibration.get("cameras", {}).items():
        lines.append(f"    {name}: {{ latency_ms: {e['latency_ms']:.1f}, "
                     f"latency_sigma_ms: {e['latency_sigma_ms']:.1f}, "
                     f"hand_T_cam_sigma_mm: {max(e['sigma_mm']):.2f}, "
                     f"hand_T_cam_sigma_deg: {max(e['sigma_deg']):.3f} }}")
    if "gelsight" in calibration:
        g = calibration["gelsight"]
        lines.append(f"  gelsight: {{ hand_T_gel_sigma_mm: {max(g['sigma_mm']):.2f}, "
                     f"hand_T_gel_sigma_deg: {max(g['sigma_deg']):.3f} }}")
    return "\n".join(lines) + "\n"


def missing_inputs(diag: dict) -> list[str]:
    """Plain sentences on what the log lacked."""
    out = []
    streams = diag["streams"]
    for s in streams["missing"]:
        out.append(f"no {s} stream in the log" + (" (no touch: vision only)" if s == "gelsight" else ""))
    for s, g in streams["gaps"].items():
        out.append(f"{s}: {g['count']} gap(s), about {g['missing_records']} records dropped "
                   f"(longest {g['longest_s']:.3f} s)")
    for s, n in streams["out_of_order_dropped"].items():
        out.append(f"{s}: {n} out-of-order record(s) dropped")
    if diag["counts"].get("undecodable_frames"):
        out.append(f"{diag['counts']['undecodable_frames']} color frame(s) could not be decoded (skipped)")
    return out


def _stopped_partial(writer: LogWriter, reader, stop: Interrupted, first: int | None,
                     last: int | None, records: int) -> Interrupted:
    """Finish an interrupted replay's output as partial; the ``Interrupted`` to raise, saying so."""
    span = reader.time_range_ns
    total_s = 0.0 if span is None else (span[1] - span[0]) / 1e9
    covered_s = 0.0 if first is None else (last - first) / 1e9
    reason = str(stop).split(";")[0]
    writer.close(partial={"reason": reason, "input_covered_s": f"{covered_s:.3f}",
                          "input_duration_s": f"{total_s:.3f}", "records": str(records),
                          "final_estimate": "none"})
    return Interrupted(stop.signum, f"partial output {writer.path} holds {covered_s:.1f} s of the input's "
                                    f"{total_s:.1f} s, marked partial")


class _EstimateOnly:
    """The sink's writer during replay: inputs are already copied, so only estimates and POEs go out."""

    def __init__(self, writer):
        self._w = writer

    def write(self, record) -> None:
        pass

    def __getattr__(self, name):
        return getattr(self._w, name)


class _Waited:
    """Iterates ``source`` and sums the seconds spent waiting for its items (the reader behind)."""

    def __init__(self, source):
        self.source, self.seconds = source, 0.0

    def __iter__(self):
        it = iter(self.source)
        while True:
            t0 = time.perf_counter()
            try:
                item = next(it)
            except StopIteration:
                return
            finally:
                self.seconds += time.perf_counter() - t0
            yield item


def _progress(it, enabled: bool):
    from tqdm import tqdm

    # disable=None: a bar only on an interactive stderr, never in pipes or CI logs
    return tqdm(it, desc="replay", unit="rec", disable=None if enabled else True, leave=False)
