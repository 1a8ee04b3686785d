"""Writing figures out: numpy-aware JSON (to a file or stdout) and markdown tables.

Every command that reports figures takes ``--json PATH`` (``-`` = stdout) and writes through
``write_json``, so scripts get the same JSON shape from every command.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vtloc.frontends.core.errors import OutputError
from vtloc.frontends.core.outputs import os_error_text, write_bytes


def to_jsonable(obj: Any) -> Any:
    """A plain JSON tree from dicts, lists, dataclasses, numpy arrays and scalars.

    Non-finite floats become None, since strict JSON has no NaN or infinity.
    """
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [to_jsonable(v) for v in obj]
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, (str, int, bool)) or obj is None:
        return obj
    if isinstance(obj, Path):
        return str(obj)
    return str(obj)


def dumps(obj: Any, indent: int | None = 2) -> str:
    return json.dumps(to_jsonable(obj), indent=indent, allow_nan=False)


def write_json(path_or_dash: str | Path, obj: Any, *, inputs: Sequence = (), overwrite: bool = True) -> None:
    """Write ``obj`` as JSON to a path, or to stdout when the path is ``-``.

    The file is written beside its target and renamed into place (``outputs.AtomicFile``): never onto one
    of ``inputs``, never half-written; ``overwrite=False`` refuses an existing file. Failures are
    ``OutputError`` naming the path.
    """
    text = dumps(obj) + "\n"
    if str(path_or_dash) == "-":
        if sys.stdout is None:
            raise OutputError("stdout is closed: cannot write the JSON there (give --json PATH)")
        try:
            sys.stdout.write(text)
            sys.stdout.flush()
        except BrokenPipeError:
            raise
        except (OSError, ValueError) as exc:
            text = os_error_text(exc) if isinstance(exc, OSError) else str(exc)
            raise OutputError(f"stdout: could not write the JSON: {text}") from exc
        return
    write_bytes(Path(path_or_dash), text, inputs=inputs, overwrite=overwrite, what="the JSON")


def _cell(v: Any) -> str:
    if isinstance(v, (float, np.floating)):
        if not math.isfinite(float(v)):
            return "–"
        return f"{float(v):.4g}"
    return str(v).replace("|", "\\|").replace("\n", " ")


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub-flavoured markdown table; floats are shown with 4 significant digits."""
    head = [_cell(h) for h in headers]
    body = [[_cell(v) for v in row] for row in rows]
    for i, row in enumerate(body):
        if len(row) != len(head):
            raise ValueError(f"markdown_table: row {i} has {len(row)} cells, headers have {len(head)}")
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines)
