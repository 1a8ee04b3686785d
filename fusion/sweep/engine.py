"""Run a sweep's trials, one after another or as Ray tasks, and stream their outcomes to a JSON document.

A ``Trial`` is a key (unique in the sweep and stable across runs: the resume key), a module-level
function and its keyword arguments, and the seed it stands for. ``run_sweep`` runs the trials that a
resumed document does not already hold, in this process (``workers`` 1, no address) or on Ray
(``ray_backend``), and rewrites the document as each one finishes. A trial that raises is an outcome
like any other, with its seed and cause; it never ends the sweep.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from vtloc.fusion.sweep.document import load_finished, write_atomic
from vtloc.fusion.sweep.trial import Outcome, Trial, call_trial

log = logging.getLogger(__name__)


@dataclass
class SweepResult:
    """The outcomes in plan order, and how the sweep ran."""

    outcomes: list[Outcome]
    backend: str
    workers: int
    wall_s: float
    cpu_s: float
    resumed: int

    @property
    def results(self) -> list:
        return [o.result for o in self.outcomes if o.ok]

    @property
    def failures(self) -> list[Outcome]:
        return [o for o in self.outcomes if not o.ok]

    def describe(self) -> str:
        """One line: how many trials ran where, and what they cost."""
        failed = f", {len(self.failures)} failed" if self.failures else ""
        return (f"{len(self.outcomes)} trials ({self.resumed} resumed{failed}) on {self.backend}, "
                f"{self.workers} worker(s): {self.wall_s:.1f} s wall, "
                f"{sum(o.cpu_s for o in self.outcomes):.1f} s CPU in the trials")

    def failure_lines(self) -> list[str]:
        return [f"failed: {o.key} (seed {o.seed}): {o.cause}" for o in self.failures]


def serial_outcomes(trials: Iterable[Trial]) -> Iterator[dict]:
    for t in trials:
        yield call_trial(t.fn, t.kwargs, t.key, t.seed)


def run_sweep(trials: list[Trial], *, workers: int = 1, ray_address: str | None = None,
              json_path: str | Path | None = None, plan_args: dict | None = None, resume: bool = False,
              document: Callable[[list[Outcome]], dict] | None = None, progress: bool = True,
              desc: str = "trials") -> SweepResult:
    """Run ``trials``; with ``json_path``, rewrite it as each finishes (``document`` gives the figures
    that go beside the outcomes in it; the final document is the caller's to write).

    ``plan_args``: the arguments that shaped the plan, recorded so that ``resume`` can refuse another
    sweep's file. ``workers`` > 1 or a ``ray_address`` runs the trials as Ray tasks.
    """
    keys = [t.key for t in trials]
    if len(set(keys)) != len(keys):
        raise ValueError("run_sweep: trial keys must be unique")
    plan_args = dict(plan_args or {})
    t0, c0 = time.perf_counter(), time.process_time()
    done: dict[str, Outcome] = {}
    if resume:
        if json_path is None:
            raise ValueError("run_sweep: resume needs a JSON path")
        wanted = set(keys)
        for key, o in load_finished(json_path, plan_args).items():
            if key in wanted:
                done[key] = Outcome(key, o.get("seed"), True, o.get("result"), "", *o.get("timing", (0.0, 0.0)))
        log.info("resuming %s: %d of %d trials already finished", json_path, len(done), len(trials))
    resumed = len(done)
    todo = [t for t in trials if t.key not in done]
    use_ray = workers > 1 or ray_address is not None
    backend = "ray" if use_ray else "serial"

    def snapshot() -> SweepResult:
        ordered = [done[k] for k in keys if k in done]
        return SweepResult(ordered, backend, workers, time.perf_counter() - t0, time.process_time() - c0, resumed)

    def flush() -> None:
        if json_path is not None and str(json_path) != "-":
            result = snapshot()
            body = document(result.outcomes) if document is not None else {}
            write_atomic(json_path, {**body, "sweep": sweep_block(result, plan_args, len(trials), False)})

    if json_path is not None and str(json_path) != "-":
        flush()       # the plan is on disk before the first trial ends
    if use_ray:
        from vtloc.fusion.sweep.ray_backend import ray_outcomes

        stream = ray_outcomes(todo, workers, ray_address)
    else:
        stream = serial_outcomes(todo)
    from tqdm import tqdm

    bar = tqdm(total=len(trials), initial=resumed, desc=desc, unit="trial", file=sys.stderr,
               disable=None if progress else True, leave=False)
    try:
        for raw in stream:
            outcome = Outcome(**raw)
            done[outcome.key] = outcome
            if not outcome.ok:
                log.error("trial %s (seed %s) failed: %s", outcome.key, outcome.seed, outcome.cause)
            flush()
            bar.update(1)
    finally:
        bar.close()
        close = getattr(stream, "close", None)
        if close is not None:
            close()
    return snapshot()


def sweep_block(result: SweepResult, plan_args: dict, planned: int, complete: bool) -> dict:
    """The document's ``sweep`` entry. Everything but ``run`` is the same for any run of the same plan
    (whatever the workers, resumed or not); ``run`` says how this one ran."""
    return {"args": plan_args, "complete": complete, "planned": planned, "finished": len(result.outcomes),
            "failed": len(result.failures), "outcomes": [o.to_json() for o in result.outcomes],
            "run": {"backend": result.backend, "workers": result.workers, "wall_s": result.wall_s,
                    "cpu_s_driver": result.cpu_s, "resumed": result.resumed,
                    "trial_cpu_s": sum(o.cpu_s for o in result.outcomes),
                    "timings": {o.key: {"wall_s": o.wall_s, "cpu_s": o.cpu_s} for o in result.outcomes},
                    "load_average": list(os.getloadavg())}}


def final_document(result: SweepResult, figures: dict, plan_args: dict, planned: int) -> dict:
    """The complete document: the command's figures beside the sweep block."""
    return {**figures, "sweep": sweep_block(result, plan_args, planned, complete=True)}
