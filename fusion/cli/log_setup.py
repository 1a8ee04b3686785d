"""Logging configuration for the command line. Only ``vtloc.fusion.cli.main`` calls this; library code
never configures handlers (it only logs through ``logging.getLogger(__name__)``)."""

from __future__ import annotations

import logging
import sys

_FORMAT = "vtloc: %(levelname)s: %(message)s"
_VERBOSE_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


def configure(verbosity: int = 0) -> None:
    """Warnings and errors by default; ``-v`` adds info, ``-vv`` debug with logger names and times.

    Messages go to stderr so that ``--json -`` output on stdout stays machine-readable.
    """
    level = logging.WARNING if verbosity <= 0 else logging.INFO if verbosity == 1 else logging.DEBUG
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(_VERBOSE_FORMAT if verbosity >= 2 else _FORMAT))
    root = logging.getLogger()
    for old in list(root.handlers):
        root.removeHandler(old)
    root.addHandler(handler)
    root.setLevel(logging.WARNING)
    logging.getLogger("vtloc").setLevel(level)   # third-party libraries stay at warning level
    logging.captureWarnings(True)
