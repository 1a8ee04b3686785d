"""The JSON document of a sweep, rewritten as each trial finishes.

The file holds what the command's final ``--json`` holds, so that a sweep that is killed halfway has
the same shape: its finished trials in plan order, each with its key, seed and outcome, and under
``sweep`` what was planned and how far it got (``complete`` false until the end). Every rewrite goes to
a temporary file in the same folder that then replaces the old one, so a kill never leaves half a file.

``--resume`` reads it back: the arguments that shaped the plan must be the same (else it refuses, naming
the first difference), finished trials are kept and skipped, and failed ones are run again (a pure
trial fails the same way, and one that failed for a reason outside it gets another chance).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from vtloc.frontends.core.errors import InputError
from vtloc.fusion.eval.report import dumps, write_json


def write_atomic(path: str | Path, obj: Any) -> None:
    """``obj`` as JSON into ``path``, all or nothing."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(dumps(obj) + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_document(path_or_dash: str | Path, obj: Any) -> None:
    """The final document: to stdout for ``-``, else atomically into the file."""
    if str(path_or_dash) == "-":
        write_json("-", obj)
    else:
        write_atomic(path_or_dash, obj)


def load_finished(path: str | Path, plan_args: dict) -> dict[str, dict]:
    """The outcomes a previous run of the same sweep left in ``path``, by trial key (successes only).

    A missing file resumes nothing. A file of another sweep (other arguments) is refused.
    """
    path = Path(path)
    if not path.exists():
        return {}
    try:
        doc = json.loads(path.read_text())
        sweep = doc["sweep"]
        previous = sweep["args"]
        outcomes = sweep["outcomes"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"--resume: {path} is not the JSON of a sweep ({exc})") from None
    expected = json.loads(dumps(plan_args))
    for key in sorted(set(previous) | set(expected)):
        if previous.get(key) != expected.get(key):
            raise InputError(f"--resume: {path} was written with {key}={previous.get(key)!r}, this run has "
                             f"{expected.get(key)!r}; resume with the same arguments, or write elsewhere")
    timings = (sweep.get("run") or {}).get("timings") or {}
    finished = {}
    for o in outcomes:
        if o.get("ok"):
            t = timings.get(o["key"]) or {}
            finished[o["key"]] = {**o, "timing": (float(t.get("wall_s") or 0.0), float(t.get("cpu_s") or 0.0))}
    return finished
