"""A robot's copy of its storey's map, kept current by the graph's changes.

:class:`LocalMap` reads the storey's features once, indexes them locally (STRtree) and answers
the localizer's per-step question (:meth:`LocalMap.__call__`) without asking the store. A
:class:`Follower` thread applies the graph's changes to it:

- ``bimloc serve``: the change feed ``/api/changes`` (Server-Sent Events), resumed with
  ``Last-Event-ID`` after a dropped connection; a switch is applied in place, any other change
  (an update, a re-ingest, a ``reset`` after a server restart) reloads the storey;
- another SPARQL endpoint (Fuseki has no push): the change log's counter is polled
  (``poll_s``, one triple read, :mod:`bimloc.query.changes`); when it moved, the switches
  numbered since are read and applied in place, and a number that is no switch (a model
  commit) reloads the storey;
- an embedded store this process owns: nobody else can write it, so nothing to follow.

``version`` counts the changes applied, so a caller caching answers (the localizer reuses one
while the robot stays near where it asked) knows when to ask again.
"""

from __future__ import annotations

import dataclasses
import json
import threading
import time
from collections.abc import Callable
from typing import Any

import httpx

from bimloc import ontology
from bimloc.query import changes
from bimloc.query import map as qmap
from bimloc.query.features import MapFeature, from_json
from bimloc.query.index import StoreyMap
from bimloc.query.store import GraphStore
from bimloc.query.toggle import sensor_iri


class LocalMap:
    """One storey's map held in memory: every feature (indexed once) and which of them are
    perceivable by ``sensor`` now. Thread-safe: the follower applies changes while the
    localizer asks."""

    def __init__(self, store: GraphStore, storey_iri: str, sensor: str = "lidar2d") -> None:
        self.store, self.storey, self.sensor = store, storey_iri, sensor_iri(sensor)
        self._sensor_name = sensor
        self._lock = threading.Lock()
        self.version = 0
        self.resume_id: str | None = None  # feed position the map was read at (bimloc serve)
        self.log_head = 0  # the change log's counter the map was read at (polled endpoints)
        self.applied: list[dict[str, Any]] = []  # the changes applied, in order (for tests, logs)
        self.reload()

    def reload(self) -> None:
        """Read the storey's map again: from ``bimloc serve``'s ``/api/map`` (its in-process
        index, with the feed position it was read at), else by the map queries."""
        url = getattr(getattr(self.store, "endpoints", None), "storey_map", None)
        if self.store.generation is None and not url:  # polled: the log's counter before the read
            self.log_head = changes.head(self.store.select(changes.HEAD))
        if url:
            got = self.store.client.get(url, params={"storey": self.storey, "sensor": self._sensor_name})  # type: ignore[attr-defined]
            if got.status_code == 200:
                body = got.json()
                self.resume_id = f"{body['epoch']}:{body['generation']}"
                self._install([from_json(d) for d in body["features"]])
                return
        self._install(qmap.storey_features(self.store, self.storey, self._sensor_name))

    def _install(self, feats: list[MapFeature]) -> None:
        base = [dataclasses.replace(f, perceivable=True) for f in feats]
        sm = StoreyMap.of(base)
        on = {f.iri for f in feats if f.perceivable}
        with self._lock:
            self._map, self._on = sm, on
            self.version += 1

    def __call__(self, x: float, y: float, radius: float) -> list[MapFeature]:
        """Perceivable features within ``radius`` m of (x, y), storey frame, ordered by IRI
        (as :func:`bimloc.query.map.near` answers)."""
        with self._lock:
            sm, on = self._map, self._on
        return [sm.features[i] for i in sm.within(float(x), float(y), float(radius)) if sm.iris[i] in on]

    def apply(self, change: dict[str, Any]) -> None:
        """Apply one change: a switch for our sensor in place, anything else by reloading."""
        kind = change.get("kind")
        if kind == "toggle":
            if change.get("sensor") != self.sensor:
                return
            feats = set(change.get("features") or ())
            with self._lock:
                known = feats & set(self._map.iris)
                if change.get("action") == "disable":
                    self._on = self._on - known
                else:
                    self._on = self._on | known
                self.version += 1
                self.applied.append(change)
            return
        if kind in ("hello", None):
            return
        self.reload()
        with self._lock:
            self.applied.append(change)


_MAX_SWITCHES_READ = 1000  # more changes than this since the last poll: reload instead


class Follower:
    """A daemon thread applying the graph's changes to a :class:`LocalMap` until :meth:`stop`.
    ``on_change(change)`` is called after each change is applied (for logs and benchmarks)."""

    def __init__(
        self,
        local: LocalMap,
        feed_url: str | None,
        poll_s: float = 0.5,
        headers: dict[str, str] | None = None,
        on_change: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        self.local, self.feed_url, self.poll_s = local, feed_url, poll_s
        self.headers = dict(headers or {})
        self.on_change = on_change
        self._stop = threading.Event()
        self.connected = threading.Event()  # the feed answered (or the first poll is done)
        self.errors = 0
        self.last_id: str | None = local.resume_id  # resume from where the map was read
        target = self._feed if feed_url else self._poll
        self.thread = threading.Thread(target=target, name="bimloc-follow", daemon=True)

    def start(self) -> Follower:
        self.thread.start()
        return self

    def stop(self, timeout_s: float = 1.0) -> None:
        self._stop.set()
        self.thread.join(timeout_s)

    def _apply(self, change: dict[str, Any]) -> None:
        self.local.apply(change)
        if self.on_change is not None:
            self.on_change(change)

    # -- bimloc serve: Server-Sent Events ---------------------------------------------------
    def _feed(self) -> None:
        assert self.feed_url is not None
        # read timeout: a feed without even a heartbeat for this long is dead; reconnect
        timeout = httpx.Timeout(5.0, read=60.0)
        with httpx.Client(timeout=timeout, headers=self.headers) as client:
            while not self._stop.is_set():
                headers = {"Accept": "text/event-stream"}
                if self.last_id:
                    headers["Last-Event-ID"] = self.last_id
                try:
                    with client.stream("GET", self.feed_url, headers=headers) as r:
                        r.raise_for_status()
                        self._events(r)
                except Exception:  # a lost feed, or a reload that failed: count, connect again
                    self.errors += 1
                self._stop.wait(0.5)

    def _events(self, r: httpx.Response) -> None:
        kind, data, ident = "message", "", None
        for line in r.iter_lines():
            if self._stop.is_set():
                return
            if line == "":
                if data:
                    change = {"kind": kind, **json.loads(data)}
                    if kind == "hello" and not self.connected.is_set() and self.last_id is None:
                        # the map was not read from the feed's server: what changed between
                        # reading it and this first connection
                        self.local.reload()
                    if kind in ("hello", "reset"):
                        self.connected.set()
                    if kind != "hello":
                        self._apply(change)
                    if ident:
                        self.last_id = ident
                kind, data, ident = "message", "", None
            elif line.startswith(":"):
                continue
            else:
                name, _, value = line.partition(":")
                value = value[1:] if value.startswith(" ") else value
                if name == "event":
                    kind = value
                elif name == "data":
                    data = f"{data}\n{value}" if data else value
                elif name == "id":
                    ident = value

    # -- other endpoints: poll the change log's counter ------------------------------------
    # the numbers wanted are known (VALUES): looked up, not filtered out of every switch made
    _SWITCHES = (
        ontology.sparql_prefixes()
        + f"""SELECT ?act ?number ?action ?sensor ?time ?f WHERE {{ VALUES ?number {{ NUMBERS }}
  GRAPH <{ontology.TOGGLE_GRAPH}> {{
  ?act <{ontology.CHANGE_NUMBER}> ?number ; a blc:FeatureToggle ; blc:action ?action ;
       blc:sensor ?sensor ; prov:startedAtTime ?time ; blc:affected ?f . }} }} ORDER BY ?number ?act"""
    )

    def _poll(self) -> None:
        # from where the map was read: the counter read before it (a switch made while the
        # map was read is applied again, which changes nothing)
        seen = self.local.log_head
        while not self._stop.is_set():
            try:
                now = changes.head(self.local.store.select(changes.HEAD))
                if now < seen:  # the log started again (the dataset was replaced): reload
                    self._apply({"kind": "reset", "number": now})
                elif now > seen:
                    self._since(seen, now)
                seen = now
                self.connected.set()
            except Exception:  # an unreachable endpoint, a failed reload: again at the next poll
                self.errors += 1
            self._stop.wait(self.poll_s)

    def _since(self, seen: int, now: int) -> None:
        """Apply the log's changes numbered ``seen + 1 .. now``: the switches in place; if any
        number is not a switch (a model commit), reload the storey's map."""
        if now - seen > _MAX_SWITCHES_READ:  # away for long: the map as it is now
            self._apply({"kind": "reset", "number": now})
            return
        numbers = " ".join(str(n) for n in range(seen + 1, now + 1))
        found: dict[int, dict[str, Any]] = {}
        for r in self.local.store.select(self._SWITCHES.replace("NUMBERS", numbers)):
            number = int(r["number"].value)
            c = found.setdefault(
                number,
                {
                    "kind": "toggle",
                    "activity": r["act"].value,
                    "action": r["action"].value,
                    "sensor": r["sensor"].value,
                    "features": [],
                    "time": r["time"].value,
                    "number": number,
                },
            )
            c["features"].append(r["f"].value)
        for number in sorted(found):
            self._apply(found[number])
        if len(found) < now - seen:  # applying it reloads the storey's map
            self._apply({"kind": "commit", "number": now})


def follow(
    store: GraphStore, storey_iri: str, sensor: str = "lidar2d", **kw: Any
) -> tuple[LocalMap, Follower | None]:
    """The storey's map held locally, and the thread keeping it current (None for an embedded
    store, which only this process writes). The follower is started and connected (or has
    polled once, or gave up waiting 5 s) before this returns."""
    local = LocalMap(store, storey_iri, sensor)
    if store.generation is not None:
        return local, None
    endpoints = getattr(store, "endpoints", None)
    feed = getattr(endpoints, "changes", None)
    follower = Follower(local, feed, **kw).start()
    follower.connected.wait(5.0)
    return local, follower


def wait_until(predicate: Callable[[], bool], timeout_s: float, step_s: float = 0.01) -> bool:
    """Poll ``predicate`` until it holds or ``timeout_s`` passes (for callers and tests)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(step_s)
    return predicate()
