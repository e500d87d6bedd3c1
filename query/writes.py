"""The endpoint's writes: one at a time, on one thread, switches before association batches.

A fleet sends an association batch per robot per second, and a BIM engineer's switch has to
reach every robot within a second. With one writer and first-come order, a switch waited
behind every batch already queued (and, on executor threads, for a thread those batches held
while they waited for the lock). Here writes wait in a priority queue instead: ``URGENT``
(switches, SPARQL updates, Graph Store writes: what changes the map) before ``BULK`` (the
robots' association batches), each class in arrival order. A batch still commits whole, in
its own transaction; it only commits later when a switch arrives. Batches that leave the map
alone are also written in groups (:class:`Grouped`): one commit for all those waiting.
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
            _settle(fut, fn)


class Grouped:
    """Items (association batches) written together: ``submit(item)`` queues it, and one
    ``BULK`` write commits every item waiting (at most ``max_items``) by ``commit(items)``,
    which returns one result per item. A store pays its commit (a disk sync) once per group
    instead of once per item, so a fleet's batches do not queue behind each other's syncs.
    If a group's commit fails, its items are committed one by one, so one bad item fails
    alone."""

    def __init__(
        self, writes: WriteQueue, commit: Callable[[list[Any]], list[Any]], max_items: int = 64
    ) -> None:
        self.writes, self.commit, self.max_items = writes, commit, max_items
        self._pending: list[tuple[Any, Future]] = []
        self._lock = threading.Lock()
        self._queued = False  # a group write is queued and not yet started
        self.groups = 0  # group writes done (for tests, benchmarks)

    def submit(self, item: Any) -> Future:
        fut: Future = Future()
        with self._lock:
            self._pending.append((item, fut))
            if not self._queued:
                self._queued = True
                self.writes.submit(self._drain, BULK)
        return fut

    def waiting(self) -> int:
        """Items queued and not yet in a group being written."""
        with self._lock:
            return len(self._pending)

    def _drain(self) -> None:
        with self._lock:
            group, self._pending = self._pending[: self.max_items], self._pending[self.max_items :]
            if self._pending:  # more than one group's worth: the rest in the next write
                self.writes.submit(self._drain, BULK)
            else:
                self._queued = False
        live = [(item, fut) for item, fut in group if fut.set_running_or_notify_cancel()]
        if not live:
            return
        self.groups += 1
        try:
            done = self.commit([item for item, _ in live])
        except BaseException:
            for item, fut in live:
                _settle(fut, lambda item=item: self.commit([item])[0])
            return
        for (_, fut), result in zip(live, done, strict=True):
            fut.set_result(result)


def _settle(fut: Future, fn: Callable[[], Any]) -> None:
    try:
        fut.set_result(fn())
    except BaseException as exc:  # handed to the waiting request
        # pyoxigraph results must be dropped on the thread that made them: cut the
        # exception loose from the frames (and the iterators they hold) here.
        exc.__traceback__ = exc.__context__ = exc.__cause__ = None
        fut.set_exception(exc)
