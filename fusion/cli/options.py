"""Option types shared by the commands: numbers parsed and checked by argparse, so that a bad value is a
usage error naming the option and the value (exit 2), never a traceback; and ``--force``.

Each type is a callable that argparse calls with the option's text; it raises ``ArgumentTypeError`` with
a plain sentence. NaN and infinities are refused everywhere: no option means them.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def finite_float(text: str) -> float:
    """Any finite number."""
    return _number(text)


def positive_float(text: str) -> float:
    """A finite number above 0."""
    value = _number(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def nonnegative_float(text: str) -> float:
    """A finite number, 0 or more."""
    value = _number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {text}")
    return value


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def positive_int(text: str) -> int:
    """A whole number, 1 or more."""
    value = _integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def nonnegative_int(text: str) -> int:
    """A whole number, 0 or more."""
    value = _integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {value}")
    return value


def float_list(count: int, names: str) -> Callable[[str], tuple[float, ...]]:
    """A comma list of exactly ``count`` finite numbers, e.g. ``float_list(3, "X,Y,Z")``."""

    def parse(text: str) -> tuple[float, ...]:
        parts = [p.strip() for p in text.split(",")]
        if len(parts) != count:
            raise argparse.ArgumentTypeError(f"expected {count} comma-separated numbers {names}, got {text!r}")
        values = []
        for name, part in zip(names.split(","), parts):
            try:
                values.append(_number(part))
            except argparse.ArgumentTypeError as exc:
                raise argparse.ArgumentTypeError(f"{name} in {text!r}: {exc}") from None
        return tuple(values)

    parse.__name__ = names      # argparse names the type in its messages
    return parse


def add_force(parser: argparse.ArgumentParser) -> None:
    """``--force``: replace outputs that exist (never an input: those are refused regardless)."""
    parser.add_argument("--force", action="store_true",
                        help="overwrite output files that exist (an output that is an input is always refused)")
