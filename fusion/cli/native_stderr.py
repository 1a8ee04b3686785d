"""Native libraries' stderr as debug log lines.

ur-rtde writes its own messages straight to file descriptor 2 from C++ ("RTDEReceiveInterface boost
system Exception: End of file", "reconnecting..."), so a lost controller would print half a dozen lines
beside vtloc's one. Inside ``native_stderr_as_debug()`` descriptor 2 is a pipe whose lines are logged at
debug level (shown with ``-vv``), while Python's ``sys.stderr``, and the logging handlers on it, keep
writing to the real stderr through a duplicate of it.
"""

from __future__ import annotations

import logging
import os
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

log = logging.getLogger(__name__)


def _pump(fd: int) -> None:
    with os.fdopen(fd, "rb") as pipe:
        for raw in pipe:
            line = raw.decode(errors="replace").rstrip()
            if line:
                log.debug("native: %s", line)


@contextmanager
def native_stderr_as_debug() -> Iterator[None]:
    """Route writes to descriptor 2 from native code into ``log.debug``; Python's stderr is unchanged."""
    old = sys.stderr
    if old is None:
        yield
        return
    try:
        old.flush()
        saved = os.dup(2)
        read_fd, write_fd = os.pipe()
    except (OSError, ValueError):       # no descriptor 2 to speak of: leave everything as it is
        yield
        return
    py_err = os.fdopen(saved, "w", buffering=1, encoding=getattr(old, "encoding", None) or "utf-8",
                       errors="backslashreplace")
    handlers = [h for h in logging.getLogger().handlers
                if isinstance(h, logging.StreamHandler) and h.stream is old]
    os.dup2(write_fd, 2)
    os.close(write_fd)
    sys.stderr = py_err
    for h in handlers:
        h.setStream(py_err)
    pump = threading.Thread(target=_pump, args=(read_fd,), name="vtloc-native-stderr", daemon=True)
    pump.start()
    try:
        yield
    finally:
        py_err.flush()
        os.dup2(saved, 2)          # closes the pipe's last write end: the pump reads to the end and stops
        sys.stderr = old
        for h in handlers:
            h.setStream(old)
        pump.join(timeout=0.5)
        py_err.close()
