"""An iterator run ahead on a background thread, so that reading a log overlaps the estimation.

A replay reads, decompresses and decodes its log (and copies the inputs into the output) on one thread,
and runs the frontends on another. Both lean on code that releases the GIL (zstd, JPEG decoding, OpenCV,
numpy), so on two cores they overlap. Items come out in the order the source made them; the queue is
bounded, so memory stays bounded; an exception in the source is raised again in the consumer's thread at
the item where it happened. Closing the prefetch (or leaving its ``with`` block) stops the source.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Iterable, Iterator

log = logging.getLogger(__name__)

_END = object()


class _Failure:
    def __init__(self, exc: BaseException):
        self.exc = exc


class Prefetch:
    """``for item in Prefetch(source, max_items)``: ``source`` iterated on a thread, at most ``max_items`` ahead."""

    def __init__(self, source: Iterable, max_items: int = 32, name: str = "vtloc-prefetch"):
        if max_items < 1:
            raise ValueError(f"max_items must be at least 1, got {max_items}")
        self._queue: queue.Queue = queue.Queue(max_items)
        self._stop = threading.Event()
        self._done = False
        self._thread = threading.Thread(target=self._produce, args=(iter(source),), name=name, daemon=True)
        self._thread.start()

    def _put(self, item) -> bool:
        while not self._stop.is_set():
            try:
                self._queue.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _produce(self, source: Iterator) -> None:
        try:
            for item in source:
                if not self._put(item):
                    return
        except BaseException as exc:  # handed to the consumer, raised there
            self._put(_Failure(exc))
            return
        self._put(_END)

    def __iter__(self) -> Iterator:
        while not self._done:
            item = self._queue.get()
            if item is _END:
                self._done = True
                return
            if isinstance(item, _Failure):
                self._done = True
                raise item.exc
            yield item

    def close(self) -> None:
        """Stop the source and wait for its thread (the item it is making is dropped)."""
        self._stop.set()
        self._done = True
        while True:                       # unblock a producer waiting on a full queue
            try:
                self._queue.get_nowait()
            except queue.Empty:
                break
        self._thread.join(timeout=5.0)
        if self._thread.is_alive():
            log.warning("the prefetch thread did not stop within 5 s")

    def __enter__(self) -> Prefetch:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
