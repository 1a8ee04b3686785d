"""The estimation pipeline on its own thread, so the online control loop never waits for a frontend.

The online session reads the robot and the sensors and commands motion; the frontends (POE, edge
solves, iSAM2 updates) take tens to hundreds of milliseconds each. Run inline, they stall the loop: robot
states come seconds apart and a touch overshoots its press depth. ``PipelineWorker`` feeds the records
to ``Pipeline.consume`` in the order they were queued (the log's order), on one thread, so the final
estimate is the same as inline. The session waits for the worker to catch up only where it needs a fresh
estimate (a goal correction) and before ``finish()``. An exception in the worker is raised again in the
session's thread at its next call.
"""

from __future__ import annotations

import logging
import queue
import threading
import time

log = logging.getLogger(__name__)

_STOP = object()


class PipelineWorker:
    def __init__(self, pipeline, max_queue: int = 0):
        self.pipeline = pipeline
        self._queue: queue.Queue = queue.Queue(max_queue)
        self._error: BaseException | None = None
        self._put_n = self._done_n = 0
        self._abandon = False
        self.max_backlog = 0
        self._thread = threading.Thread(target=self._work, name="vtloc-pipeline", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        while True:
            record = self._queue.get()
            try:
                if record is _STOP:
                    return
                if self._error is None and not self._abandon:
                    self.pipeline.consume(record)
            except BaseException as exc:  # kept and raised in the session's thread
                log.exception("pipeline worker failed")
                self._error = exc
            finally:
                self._done_n += 1

    def _raise(self) -> None:
        if self._error is not None:
            raise RuntimeError(f"the estimation pipeline failed: {self._error}") from self._error

    def put(self, record) -> None:
        self._raise()
        self._put_n += 1
        self._queue.put(record)
        self.max_backlog = max(self.max_backlog, self._queue.qsize())

    @property
    def backlog(self) -> int:
        return self._queue.qsize()

    def wait(self, timeout_s: float | None = None, tick=None) -> bool:
        """Wait until the records queued so far are consumed; ``tick()`` runs every 50 ms meanwhile (the
        session keeps reading the robot; what it queues is not waited for). False on timeout."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        target = self._put_n
        while self._done_n < target:
            self._raise()
            if deadline is not None and time.monotonic() > deadline:
                return False
            if tick is not None:
                tick()
            time.sleep(0.05)
        self._raise()
        return True

    def close(self, drain: bool = True, timeout_s: float = 0.5) -> None:
        """Stop the thread, after the queued records with ``drain``, else dropping them (an error or Ctrl-C
        must not wait for a backlog). Never raises: called on every way out."""
        self._abandon = not drain
        if self._thread.is_alive():
            self._queue.put(_STOP)
            self._thread.join(None if drain else timeout_s)
