"""Many logs replayed: each one through ``replay.replay_log`` into an output folder, as the trials of a
sweep (``fusion.sweep``: in this process or as Ray tasks, streamed to ``--json``, resumable), and a summary
over them.

A log is a trial keyed by its path; its result is small (where it went, its per-mode errors against the
truth when the log holds truth, what the reader and the pipeline found missing or damaged), and the full
replay summary goes beside its output as ``<name>.replay.json``. A log that cannot be replayed is a failed
trial with its cause; the others go on. A truncated log is read up to its last intact chunk and replayed,
and the damage is reported with it.

The summary: per mode, the median, 95th percentile and worst world-frame error over the logs with truth;
the failures grouped by cause; the logs with problems.
"""

from __future__ import annotations

import logging
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vtloc.frontends.core.errors import InputError
from vtloc.fusion.log.source import is_bag_folder
from vtloc.fusion.sweep.engine import SweepResult, final_document, run_sweep
from vtloc.fusion.sweep.trial import Trial

log = logging.getLogger(__name__)

LOG_SUFFIXES = (".mcap",)


@dataclass(frozen=True)
class BatchOptions:
    """How each log is replayed (``replay_log``'s keywords)."""

    batch: bool = False
    modes: tuple[str, ...] | None = None
    object_name: str | None = None
    compression: str = "lz4"
    heading_workers: int | None = None

    def as_dict(self) -> dict:
        return {"batch": self.batch, "modes": None if self.modes is None else list(self.modes),
                "object_name": self.object_name, "compression": self.compression}


def find_logs(paths) -> list[Path]:
    """The logs named: files and ROS 2 bag folders as given, other folders as their ``*.mcap`` (sorted, not
    recursive); no repeats."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir() and not is_bag_folder(p):
            found = sorted(q for q in p.iterdir() if q.suffix.lower() in LOG_SUFFIXES and q.is_file())
            if not found:
                raise InputError(f"{p}: a folder without .mcap logs")
            out.extend(found)
        else:
            out.append(p)            # a missing file is that log's failure, not the batch's
    unique, seen = [], set()
    for p in out:
        if p.resolve() not in seen:
            seen.add(p.resolve())
            unique.append(p)
    return unique


def output_paths(logs: list[Path], out_dir: Path) -> list[Path]:
    """``DIR/<stem>.replay.mcap`` per log; a stem seen before gets ``-2``, ``-3``, ..."""
    used: dict[str, int] = {}
    outs = []
    for p in logs:
        n = used[p.stem] = used.get(p.stem, 0) + 1
        outs.append(out_dir / (f"{p.stem}.replay.mcap" if n == 1 else f"{p.stem}-{n}.replay.mcap"))
    return outs


def replay_trial(log_path: str, out: str, batch: bool, modes, object_name, compression: str,
                 heading_workers: int | None) -> dict:
    """One log of the batch: replayed into ``out``, the full summary into ``out``'s ``.json``."""
    from vtloc.fusion.eval.report import write_json
    from vtloc.fusion.session.replay import replay_log

    result = replay_log(log_path, out, batch=batch, object_name=object_name, progress=False,
                        modes=None if modes is None else tuple(modes), heading_workers=heading_workers,
                        compression=compression)
    summary = result.to_json()
    write_json(Path(out).with_suffix(".json"), summary)
    diagnostics = summary["diagnostics"]
    scores = (summary.get("scores") or {}).get("modes") or {}
    return {"log": log_path, "out": out, "object": summary["object"], "log_duration_s": summary["log_duration_s"],
            "constrained": summary.get("constrained"),
            "errors": {m: {"trans_mm": s["world"]["trans_mm"], "rot_deg": s["world"]["rot_deg"]}
                       for m, s in scores.items()},
            "problems": [*diagnostics.get("reader_problems", []), *diagnostics.get("missing", [])]}


def summarize(results: list[dict], failures: list[dict]) -> dict:
    """Per mode the median, p95 and worst world error over the logs with truth; failures by cause."""
    modes: dict[str, dict] = {}
    names = sorted({m for r in results for m in r["errors"]})
    for m in names:
        rows = [(r["log"], r["errors"][m]) for r in results if m in r["errors"]]
        trans = np.array([e["trans_mm"] for _, e in rows], dtype=float)
        rot = np.array([e["rot_deg"] for _, e in rows], dtype=float)
        worst = int(np.nanargmax(trans)) if np.isfinite(trans).any() else 0
        modes[m] = {"logs": len(rows), "median_trans_mm": _stat(np.nanmedian, trans),
                    "p95_trans_mm": _stat(_p95, trans), "worst_trans_mm": _stat(np.nanmax, trans),
                    "worst_log": rows[worst][0], "median_rot_deg": _stat(np.nanmedian, rot),
                    "p95_rot_deg": _stat(_p95, rot), "worst_rot_deg": _stat(np.nanmax, rot)}
    by_cause: dict[str, list[dict]] = defaultdict(list)
    for f in failures:
        by_cause[f["cause"].split(":", 1)[0]].append({"log": f["log"], "cause": f["cause"]})
    return {"logs": len(results) + len(failures), "replayed": len(results), "failed": len(failures),
            "without_truth": sum(not r["errors"] for r in results), "modes": modes,
            "failures_by_cause": dict(sorted(by_cause.items())),
            "problems": {r["log"]: r["problems"] for r in results if r["problems"]}}


def _p95(values: np.ndarray) -> float:
    return np.nanpercentile(values, 95)


def _stat(fn, values: np.ndarray) -> float | None:
    return float(fn(values)) if np.isfinite(values).any() else None


@dataclass
class BatchReplay:
    """The sweep's outcomes and the summary over the logs (``document``: the ``--json`` content)."""

    sweep: SweepResult
    summary: dict
    results: list[dict]
    failures: list[dict]
    document: dict


def replay_logs(paths, out_dir: str | Path, options: BatchOptions = BatchOptions(), *, workers: int = 1,
                ray_address: str | None = None, json_path=None, resume: bool = False,
                progress: bool = True) -> BatchReplay:
    """Replay every log in ``paths`` (files or folders of ``.mcap``) into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    logs = find_logs(paths)
    outs = output_paths(logs, out_dir)
    on_ray = workers > 1 or ray_address is not None
    # replays running side by side share the cores: one heading thread each unless asked otherwise
    heading_workers = options.heading_workers or (1 if on_ray else None)
    trials = [Trial(str(p), replay_trial, {"log_path": str(p), "out": str(o), "batch": options.batch,
                                           "modes": None if options.modes is None else list(options.modes),
                                           "object_name": options.object_name, "compression": options.compression,
                                           "heading_workers": heading_workers})
              for p, o in zip(logs, outs)]
    plan_args = {"command": "replay", "logs": [str(p) for p in logs], "out_dir": str(out_dir), **options.as_dict()}

    def split(outcomes):
        results = [o.result for o in outcomes if o.ok]
        failures = [{"log": o.key, "cause": o.cause} for o in outcomes if not o.ok]
        return results, failures

    def partial(outcomes):
        results, failures = split(outcomes)
        return {"logs": results, "failures": failures}

    sweep = run_sweep(trials, workers=workers, ray_address=ray_address, json_path=json_path, plan_args=plan_args,
                      resume=resume, document=partial, progress=progress, desc="replay")
    results, failures = split(sweep.outcomes)
    summary = summarize(results, failures)
    doc = final_document(sweep, {"summary": summary, "logs": results, "failures": failures}, plan_args, len(trials))
    return BatchReplay(sweep, summary, results, failures, doc)
