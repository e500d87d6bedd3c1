"""The endpoint's writes: one at a time, on one thread, switches before association batches.

A fleet sends an association batch per robot per second, and a BIM engineer's switch has to
reach every robot within a second. With one writer and first-come order, a switch waited
behind every batch already queued (and, on executor threads, for a thread those batches held
while they waited for the lock). Here writes wait in a priority queue instead: ``URGENT``
(switches, SPARQL updates, Graph Store writes: what changes the map) before ``BULK`` (the
robots' association batches), each class in arrival order. A batch still commits whole, in
its own transaction; it only commits later when a switch arrives.
"""

from __future__ import annotations

import itertools
import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

URGENT, BULK = 0, 1
_STOP = 2  # after every write already queued


class WriteQueue:
    """``submit(fn, priority)`` runs ``fn`` on the writer thread; the future holds its result."""

    def __init__(self) -> None:
        self._q: queue.PriorityQueue[tuple[int, int, Callable[[], Any] | None, Future | None]] = (
            queue.PriorityQueue()
        )
        self._seq = itertools.count()
        self.taken = 0  # writes the writer thread has taken from the queue (started)
        self._thread = threading.Thread(target=self._run, name="bimloc-writer", daemon=True)
        self._thread.start()

    def submit(self, fn: Callable[[], Any], priority: int = URGENT) -> Future:
        if priority not in (URGENT, BULK):
            raise ValueError(f"priority must be URGENT or BULK, got {priority!r}")
        fut: Future = Future()
        self._q.put((priority, next(self._seq), fn, fut))
        return fut

    def waiting(self) -> int:
        """Writes queued and not yet started."""
        return self._q.qsize()

    def close(self) -> None:
        """Stop once the writes already queued are done."""
        self._q.put((_STOP, next(self._seq), None, None))

    def _run(self) -> None:
        while True:
            _, _, fn, fut = self._q.get()
            self.taken += 1
            if fn is None or fut is None:
                return
            if not fut.set_running_or_notify_cancel():
                continue
            try:
                fut.set_result(fn())
            except BaseException as exc:  # handed to the waiting request
                # pyoxigraph results must be dropped on the thread that made them: cut the
                # exception loose from the frames (and the iterators they hold) here.
                exc.__traceback__ = exc.__context__ = exc.__cause__ = None
                fut.set_exception(exc)
