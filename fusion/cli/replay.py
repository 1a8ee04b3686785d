"""``vtloc replay LOG.mcap --out OUT.mcap``: the fused pipeline on a recorded log (DESIGN §8.2).

The inputs are copied into OUT.mcap unchanged and the estimates (object pose and covariance per update,
POE overlays, the mesh at the final estimate) are written alongside, for Foxglove. ``--batch`` solves the
final estimate with Levenberg-Marquardt. ``--json`` writes the final fused estimate (``world_T_obj``, its
6×6 covariance, the predicted contact point), every mode's, the diagnostics (missing streams, gaps,
out-of-order records) and, when the log holds ground truth, the errors (``trans_mm``, ``rot_deg``).

The estimator and pipeline settings come from the log's ``vtloc_session`` metadata when a fused session
wrote it (so a replay reproduces the live run), else the demo's defaults.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

log = logging.getLogger(__name__)

# The output copies every input message, so its compression is a large share of the replay's CPU: on the
# 10.9 s bench log (338 MB of messages) zstd took 1.17 s for 164 MB, lz4 0.43 s for 205 MB.
COMPRESSIONS = ("lz4", "zstd", "none")
DEFAULT_COMPRESSION = "lz4"
PREFETCH_RECORDS = 256    # records read ahead of the pipeline: 13.4 s on the 10.9 s bench log, 14.4 s at 64 (RSS 585 vs 510 MB)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, help="the recorded MCAP log")
    parser.add_argument("--out", type=Path, required=True, help="output MCAP: the inputs plus the estimates")
    parser.add_argument("--batch", action="store_true", help="final estimate by batch Levenberg-Marquardt")
    parser.add_argument("--object", default=None, help="object name or YAML (default: from the log's metadata)")
    parser.add_argument("--json", metavar="PATH", help="write the final estimate and errors as JSON (- = stdout)")
    parser.add_argument("--modes", type=parse_modes, default=None,
                        help="comma list of estimator modes to run, fused among them (default: "
                             "vision,sequential,fused); without sequential the paper's edge pose and tactile "
                             "aligner are skipped")
    parser.add_argument("--heading-workers", type=_positive_int, default=None, metavar="N",
                        help="threads computing the POE headings ahead (default: one per CPU core, at most 4); "
                             "the estimate does not depend on it")
    parser.add_argument("--compression", choices=COMPRESSIONS, default=DEFAULT_COMPRESSION,
                        help="chunk compression of OUT (default lz4: about 3x less CPU than zstd when copying "
                             "the inputs, for files about 25%% larger)")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def parse_modes(text: str) -> tuple[str, ...]:
    """``--modes``: a comma list of estimator modes that includes ``fused``."""
    from vtloc.fusion.estimator.estimator import MODES

    modes = tuple(m for m in text.split(",") if m)
    if not modes or set(modes) - set(MODES) or "fused" not in modes:
        raise argparse.ArgumentTypeError(f"expected a comma list from {','.join(MODES)} including fused, got {text!r}")
    return modes


def _settings_from(metadata: dict):
    import dataclasses

    from vtloc.fusion.estimator.config import load_estimator_config
    from vtloc.fusion.pipeline.pipeline import PipelineSettings
    from vtloc.fusion.session.fused import DEMO_ESTIMATOR_OVERRIDES, DEMO_SETTINGS

    session = metadata.get("vtloc_session", {})
    base = load_estimator_config()
    if "estimator_config" in session:
        est = dataclasses.replace(base, **_tuples(json.loads(session["estimator_config"])))
    else:
        est = dataclasses.replace(base, **DEMO_ESTIMATOR_OVERRIDES)
        scen = json.loads(metadata.get("sim", {}).get("scenario_config", "{}") or "{}")
        if scen.get("play", {}).get("play_deg"):
            est = dataclasses.replace(est, play_deg=float(scen["play"]["play_deg"]))
    settings = (PipelineSettings(**_tuples(json.loads(session["pipeline_settings"])))
                if "pipeline_settings" in session else DEMO_SETTINGS)
    return est, settings


def _tuples(d: dict) -> dict:
    """JSON lists back to the tuples the frozen configs hold."""
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


def _object_name(metadata: dict, override: str | None) -> str:
    if override:
        return override
    return (metadata.get("object", {}).get("path") or metadata.get("object", {}).get("name")
            or metadata.get("sim", {}).get("object") or "box_cutter")


def replay_log(log_path: str | Path, out: str | Path, *, batch: bool = False, object_name: str | None = None,
               progress: bool = False, settings=None, modes: tuple[str, ...] | None = None,
               heading_workers: int | None = None, compression: str = DEFAULT_COMPRESSION) -> dict:
    """Replay a log through the pipeline into ``out``; returns the summary (the ``--json`` content).

    ``settings`` (PipelineSettings) overrides the ones the log's metadata names; ``modes`` (default: all,
    and it must hold ``fused``) picks the estimators to run; ``heading_workers`` the POE threads
    (``headings_ahead.default_workers`` when None); ``compression`` that of ``out``'s chunks.
    """
    from vtloc.frontends.core.rig import load_rig
    from vtloc.fusion.estimator.estimator import MODES
    from vtloc.fusion.eval.metrics import score_estimates
    from vtloc.fusion.log.prefetch import Prefetch
    from vtloc.fusion.log.reader import LogReader
    from vtloc.fusion.log.writer import LogWriter
    from vtloc.fusion.pipeline.headings import HeadingsAhead
    from vtloc.fusion.pipeline.pipeline import Pipeline
    from vtloc.fusion.session.fused import RecordingSink, estimate_json
    from vtloc.sim.objects.library import load_object

    t0 = time.perf_counter()
    with LogReader(log_path) as reader:
        metadata = reader.metadata
        rig = reader.rig or load_rig()
        model = load_object(_object_name(metadata, object_name))
        est_cfg, logged = _settings_from(metadata)
        settings = settings or logged
        ahead = HeadingsAhead(rig, settings.heading_every_m, heading_workers) if settings.poe else None
        pipeline = Pipeline(rig, model, est_cfg, modes=modes or MODES, settings=settings, batch=batch,
                            headings_ahead=ahead)
        first = last = None
        with LogWriter(out, rig=rig, compression=compression) as writer:
            # One pass over the input, on a background thread: each message is copied into the output as
            # it is read, and decoded into a record for the pipeline (see ``prefetch``).
            copy = writer.copier(reader)
            sink = RecordingSink(pipeline, None)
            sink.writer = _EstimateOnly(writer)
            # The headings are scheduled on that thread too and computed on a worker (``headings_ahead``).
            source = reader.records(tee=copy)
            waited = _Waited(Prefetch(ahead.watch(source) if ahead else source, PREFETCH_RECORDS,
                                      name="vtloc-replay-read"))
            try:
                with waited.source:
                    for record in _progress(waited, progress):
                        first = record.stamp_ns if first is None else first
                        last = record.stamp_ns
                        sink(record)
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
    wall = time.perf_counter() - t0
    scores = score_estimates(final, pipeline.estimators, sink.truth, rig.gelsight.hand_T_gel.matrix(),
                             model.config.symmetry, gel_distance_m=1e-3 * rig.gelsight.gel_distance_mm)
    diagnostics = pipeline.diagnostics()
    diagnostics["reader_skipped"] = skipped
    diagnostics["missing"] = _missing(diagnostics)
    fused = final.get("fused")
    summary = {"log": str(log_path), "out": str(out), "object": model.config.name, "batch": batch,
               **estimate_json(fused), "modes": {m: estimate_json(e) for m, e in final.items()},
               "diagnostics": diagnostics, "wall_s": wall, "copy_inputs_s": copy.seconds,
               "wait_inputs_s": waited.seconds,
               "headings_ahead": None if ahead is None else {"computed": len(ahead.worker_ms), "missed": ahead.missed,
                                                              "workers": ahead.workers,
                                                              "worker_ms_total": float(sum(ahead.worker_ms))},
               "log_duration_s": None if first is None else (last - first) / 1e9}
    if scores:
        fw = scores["modes"]["fused"]["world"]
        summary.update(trans_mm=fw["trans_mm"], rot_deg=fw["rot_deg"], scores=scores)
    return summary


def _missing(diag: dict) -> list[str]:
    """Plain sentences on what the log lacked."""
    out = []
    streams = diag["streams"]
    for s in streams["missing"]:
        out.append(f"no {s} stream in the log" + (" (no touch: vision only)" if s == "gelsight" else ""))
    for s, g in streams["gaps"].items():
        out.append(f"{s}: {g['count']} gap(s), about {g['missing_records']} records dropped (longest {g['longest_s']:.3f} s)")
    for s, n in streams["out_of_order_dropped"].items():
        out.append(f"{s}: {n} out-of-order record(s) dropped")
    if diag["counts"].get("undecodable_frames"):
        out.append(f"{diag['counts']['undecodable_frames']} color frame(s) could not be decoded (skipped)")
    return out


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

    return tqdm(it, desc="replay", unit="rec", disable=not enabled, leave=False)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from vtloc.fusion.eval.report import write_json

    summary = replay_log(args.log, args.out, batch=args.batch, object_name=args.object, progress=args.json != "-",
                         modes=args.modes, heading_workers=args.heading_workers, compression=args.compression)
    if args.json != "-":
        T = np.asarray(summary["world_T_obj"])
        sigma = np.sqrt(np.diag(np.asarray(summary["cov"])))
        print(f"replayed {args.log} -> {args.out} in {summary['wall_s']:.1f} s "
              f"({'batch' if args.batch else 'iSAM2'}; log {summary['log_duration_s'] or 0:.1f} s)")
        print(f"fused world_T_obj t = {np.round(1e3 * T[:3, 3], 2).tolist()} mm, "
              f"1σ t = {np.round(1e3 * sigma[3:], 3).tolist()} mm, constrained = {summary['constrained']}")
        if "trans_mm" in summary:
            for m, s in summary["scores"]["modes"].items():
                print(f"  {m:10s} error {s['world']['trans_mm']:.2f} mm, {s['world']['rot_deg']:.2f} deg (world)")
        for line in summary["diagnostics"]["missing"]:
            print(f"  diagnostic: {line}")
    if args.json:
        write_json(args.json, summary)
    return 0
