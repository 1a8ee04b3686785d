"""One trial of a sweep, and the call that runs it (in this process or in a Ray worker).

Every result goes through JSON before anyone uses it (``to_json_tree``), in the worker as in this
process, so a summary computed from a fresh run, a Ray run and a resumed document sees the same values.
A trial runs its BLAS and OpenMP on one thread wherever it runs: a Ray worker gets one thread from Ray,
while this process would use every core, and a threaded BLAS sums in another order, so the two would
differ in the last digits.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from vtloc.fusion.eval.report import dumps


@dataclass(frozen=True)
class Trial:
    """One unit of a sweep: ``fn(**kwargs)`` returns its JSON-able result."""

    key: str
    fn: Callable[..., Any]
    kwargs: dict = field(default_factory=dict)
    seed: int | None = None


@dataclass
class Outcome:
    """What became of a trial: its result, or the cause of its failure; and what it cost (s)."""

    key: str
    seed: int | None
    ok: bool
    result: Any = None
    cause: str = ""
    wall_s: float = 0.0
    cpu_s: float = 0.0

    def to_json(self) -> dict:
        """The document's entry (its timings go to the run block: they differ from run to run)."""
        out: dict = {"key": self.key, "seed": self.seed, "ok": self.ok}
        if self.ok:
            out["result"] = self.result
        else:
            out["cause"] = self.cause
        return out


def to_json_tree(obj: Any) -> Any:
    """``obj`` as it reads back from JSON (numpy to lists, non-finite floats to None)."""
    return json.loads(dumps(obj, indent=None))


def call_trial(fn: Callable[..., Any], kwargs: dict, key: str, seed: int | None) -> dict:
    """Run one trial, catching its failure; the fields of an ``Outcome`` (this runs in a Ray worker too)."""
    from threadpoolctl import threadpool_limits

    t0, c0 = time.perf_counter(), time.process_time()
    try:
        with threadpool_limits(limits=1):
            out = {"ok": True, "result": to_json_tree(fn(**kwargs)), "cause": ""}
    except Exception as exc:   # one failed trial is reported, never fatal to the sweep
        logging.getLogger(__name__).debug("trial %s failed", key, exc_info=True)
        out = {"ok": False, "result": None, "cause": f"{type(exc).__name__}: {exc}"}
    return {"key": key, "seed": seed, **out, "wall_s": time.perf_counter() - t0,
            "cpu_s": time.process_time() - c0}


