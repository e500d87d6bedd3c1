"""The change feeds robots follow to keep their storey's map current.

- On an endpoint without push (Fuseki): a counter in ``CHANGE_GRAPH`` that every switch moves
  in its own update (and numbers itself with), as does every model commit, so a robot polls
  one number (:data:`HEAD`) and reads the switches only when it moved (:func:`bump_text`).
- On ``bimloc serve``: :class:`ChangeLog`, the endpoint's change feed (``GET /api/changes``,
  Server-Sent Events), one event per change of the graph:

Every write the endpoint commits that robots care about (a feature switch, a SPARQL update such
as applied deviations or a re-ingest, a batch or Graph Store write to a map graph) is published
here after its commit, numbered by the store's write counter (``generation``). A client resumes
with ``?since=GENERATION`` or ``Last-Event-ID``; event ids are ``EPOCH:GENERATION``, where the
epoch changes whenever the server restarts (the counter starts again), so a client resuming
across a restart, or from before what the log still holds, gets a ``reset`` event (reload the
map) instead of silently missing changes.

Limits (SECURITY.md): at most ``max_clients`` feeds at once (else 503), a heartbeat comment
every ``heartbeat_s`` so proxies and clients see a live connection, and each feed ends after
``max_s`` (the client reconnects with Last-Event-ID), so no connection is held forever. A feed
waits on an asyncio event, never on a query worker or a map thread.
"""

from __future__ import annotations

import asyncio
import json
import threading
import time
import uuid
from collections import deque
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from typing import Any

from bimloc import ontology

_LOG = f"GRAPH <{ontology.CHANGE_GRAPH}> {{ <{ontology.CHANGE_LOG}> <{ontology.LAST_CHANGE}> ?last }}"
# the change log's counter, read by a poll: one triple
HEAD = f"SELECT ?last WHERE {{ {_LOG} }}"


def bump_text() -> tuple[str, str, str]:
    """The (DELETE, INSERT, WHERE) parts that move the change log's counter by one and bind
    ``?number`` to its new value, to join an update's own (so the change and its number are
    one transaction). A WHERE without solutions (nothing changed) moves nothing."""
    after = _LOG.replace("?last", "?number")
    where = f"OPTIONAL {{ {_LOG} }} BIND (COALESCE(?last, 0) + 1 AS ?number)"
    return _LOG, after, where


def bump_update() -> str:
    """The update operation moving the change log's counter alone (a model commit's)."""
    old, new, where = bump_text()
    return f"DELETE {{ {old} }} INSERT {{ {new} }} WHERE {{ {where} }}"


def head(rows: list[dict[str, Any]]) -> int:
    """The counter from :data:`HEAD`'s answer (0 before anything was logged)."""
    return max((int(r["last"].value) for r in rows if "last" in r), default=0)


@dataclass(frozen=True, slots=True)
class Change:
    generation: int  # the store's write counter after the change was committed
    kind: str  # "toggle", "update", "batch", "data", and on a feed "hello" / "reset"
    data: dict[str, Any] = field(default_factory=dict)
    time: float = 0.0  # when it was published, s since the epoch (UTC)


@dataclass(frozen=True, slots=True)
class FeedConfig:
    max_clients: int = 256  # feeds open at once
    heartbeat_s: float = 15.0  # comment line sent when nothing happened for this long
    max_s: float = 3600.0  # a feed ends after this long; the client resumes with Last-Event-ID
    keep: int = 10_000  # changes kept for resuming


class ChangeLog:
    """The last ``keep`` changes and the feeds waiting for the next one. ``publish`` may be
    called from any thread (writes run on executor threads); feeds run on the event loop."""

    def __init__(self, keep: int = 10_000) -> None:
        self.epoch = uuid.uuid4().hex[:12]
        self._changes: deque[Change] = deque(maxlen=keep)
        self._lock = threading.Lock()
        self._waiters: set[tuple[asyncio.AbstractEventLoop, asyncio.Event]] = set()
        self.clients = 0
        self.last = 0  # generation of the last change published (or seen at start)
        self._floor = 0  # changes after this generation are all still held

    def publish(self, generation: int, kind: str, **data: Any) -> Change:
        change = Change(generation, kind, data, time.time())
        with self._lock:
            if len(self._changes) == self._changes.maxlen and self._changes:
                self._floor = self._changes[0].generation
            self._changes.append(change)
            self.last = max(self.last, generation)
            waiters = list(self._waiters)
        for loop, ev in waiters:
            loop.call_soon_threadsafe(ev.set)
        return change

    def after(self, generation: int) -> list[Change] | None:
        """Changes after ``generation``, or None when some of them are no longer held."""
        with self._lock:
            if generation < self._floor or generation > self.last:
                return None
            return [c for c in self._changes if c.generation > generation]

    def resume_point(self, since: str | None, last_event_id: str | None) -> int | None:
        """The generation a feed continues from: ``Last-Event-ID`` (``EPOCH:GEN``; another
        epoch means the server restarted: None) or ``since``; a fresh feed starts now."""
        if last_event_id:
            epoch, _, gen = last_event_id.partition(":")
            if epoch != self.epoch or not gen.isdigit():
                return None
            return int(gen)
        if since is not None:
            return int(since) if since.isdigit() else None
        return self.last

    async def follow(self, start: int | None, cfg: FeedConfig) -> AsyncIterator[bytes]:
        """The feed's bytes: ``hello`` (or ``reset``), then each change, heartbeats between."""
        loop = asyncio.get_running_loop()
        ev = asyncio.Event()
        waiter = (loop, ev)
        with self._lock:
            self._waiters.add(waiter)
        try:
            pending = None if start is None else self.after(start)
            at = self.last
            hello = Change(
                at, "hello" if pending is not None else "reset", {"epoch": self.epoch}, time.time()
            )
            yield b"retry: 1000\n" + self.frame(hello)
            if pending is not None:
                at = start  # type: ignore[assignment]
            ends = loop.time() + cfg.max_s
            while True:
                got = self.after(at)
                if got is None:  # fell behind what the log holds: start over from now
                    at = self.last
                    yield self.frame(Change(at, "reset", {"epoch": self.epoch}, time.time()))
                for change in got or []:
                    yield self.frame(change)
                    at = change.generation
                left = ends - loop.time()
                if left <= 0:
                    return
                ev.clear()
                if self.last > at:
                    continue
                try:
                    await asyncio.wait_for(ev.wait(), timeout=min(cfg.heartbeat_s, left))
                except asyncio.TimeoutError:
                    yield b": keep-alive\n\n"
        finally:
            with self._lock:
                self._waiters.discard(waiter)

    def frame(self, change: Change) -> bytes:
        """One Server-Sent Event (``id``, ``event``, one-line JSON ``data``). ``sent`` is when
        this feed's frame was made (s since the epoch, UTC): after ``time`` (the publication)
        by as long as the event loop took to reach this feed."""
        payload = {"generation": change.generation, "time": change.time, **change.data, "sent": time.time()}
        return (
            f"id: {self.epoch}:{change.generation}\nevent: {change.kind}\n"
            f"data: {json.dumps(payload, separators=(',', ':'))}\n\n"
        ).encode()
