"""The worker side of :mod:`bimloc.query.workers`: set the process up, then answer jobs.

A job is ``{"op": "query", ...}`` (evaluate and serialise a user's query on the worker's
read-only snapshot) or ``{"op": "check_update", "text": ...}`` (everything that can be decided
about an update without the read-write store: nesting depth, rdflib's parse, pyoxigraph's parse
on an empty in-memory store; the server then runs it). The answer header always has a
``status``: 200 with ``media_type``/``kind``/``count`` and the result bytes, or an error
status with a ``message``.
"""

from __future__ import annotations

import itertools
import resource
from multiprocessing.connection import Connection
from typing import Any

import pyoxigraph as ox

from bimloc.core.errors import BimlocError
from bimloc.query import guard, results
from bimloc.query.geosparql import GeoSparqlStore
from bimloc.query.store import Bindings, Dataset, EmbeddedStore, GraphStore, Row, Stream
from bimloc.query.workers import encode


class _Checked:
    """A store whose queries first check the exact text pyoxigraph will parse (after bimloc's
    GeoSPARQL rewrite, which wraps this), so no rewrite can slip a ``SERVICE`` past the guard."""

    def __init__(self, inner: EmbeddedStore, policy: dict[str, Any]) -> None:
        self._inner = inner
        self._policy = policy

    def _check(self, text: str) -> str:
        guard.check_depth(text, self._policy["max_depth"])
        guard.refuse_remote_access(
            text,
            update=False,
            allow_load=self._policy["allow_load"],
            allow_service=self._policy["allow_service"],
        )
        return text

    def select(self, text: str, bindings: Bindings = None) -> list[Row]:
        return self._inner.select(self._check(text), bindings)

    def ask(self, text: str, bindings: Bindings = None) -> bool:
        return self._inner.ask(self._check(text), bindings)

    def construct(self, text: str, bindings: Bindings = None) -> list[ox.Triple]:
        return self._inner.construct(self._check(text), bindings)

    def stream(
        self,
        text: str,
        bindings: Bindings = None,
        timeout_s: float | None = None,
        dataset: Dataset | None = None,
    ) -> Stream:
        return self._inner.stream(self._check(text), bindings, timeout_s, dataset)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class _Snapshot:
    """The worker's read-only view, reopened when the server's store generation moves on."""

    def __init__(self, location: str, policy: dict[str, Any]) -> None:
        self.location = location
        self.policy = policy
        self.generation: int | None = None
        self.store: GraphStore | None = None

    def at(self, generation: int) -> GraphStore:
        if self.store is None or generation != self.generation:
            self.drop()
            checked = _Checked(self._open(), self.policy)
            self.store, self.generation = GeoSparqlStore(checked), generation  # type: ignore[arg-type]
        return self.store

    def _open(self, attempts: int = 3) -> EmbeddedStore:
        """A read-only open; the writer compacting files away while they are listed makes an
        open fail as stale, and the next open lists the files that replaced them."""
        for _ in range(attempts - 1):
            try:
                return EmbeddedStore(self.location, read_only=True)
            except Exception as exc:
                if not _stale(exc):
                    raise
        return EmbeddedStore(self.location, read_only=True)

    def drop(self) -> None:
        if self.store is not None:
            self.store.close()
            self.store = None


def _query(snap: _Snapshot, job: dict[str, Any]) -> tuple[dict[str, Any], bytes]:
    text = job["text"]
    guard.check_depth(text, snap.policy["max_depth"])  # before the rewrite's own parsing
    store = snap.at(int(job["generation"]))
    limits = results.Limits.of(job["timeout_s"], job["max_results"], job.get("limit_s"))
    ds = job.get("dataset") or {}
    dataset = Dataset(*(None if ds.get(k) is None else tuple(ds[k]) for k in ("default", "named")))
    result = store.stream(text, dataset=dataset or None)
    kind = "graph" if result.kind == "graph" else "solutions"
    fmt = job["formats"].get(kind)
    if fmt is None:
        return {"status": 406, "message": job["refusals"][kind]}, b""
    ser = results.serialize(result, fmt, limits)
    return {"status": 200, "media_type": ser.media_type, "kind": ser.kind, "count": ser.count}, ser.data


def _check_update(snap: _Snapshot, job: dict[str, Any]) -> tuple[dict[str, Any], bytes]:
    text, p = job["text"], snap.policy
    guard.check_depth(text, p["max_depth"])
    if job["parse"]:
        guard.refuse_remote_access(
            text, update=True, allow_load=p["allow_load"], allow_service=p["allow_service"]
        )
    guard.pyoxigraph_syntax(text, update=True)
    return {"status": 200}, b""


def _graph(snap: _Snapshot, job: dict[str, Any]) -> tuple[dict[str, Any], bytes]:
    """A Graph Store Protocol GET: one graph's triples (``graph`` an IRI, or "" for the
    default graph) or, with ``graph`` None, the whole dataset's quads, in ``format`` (a media
    type pyoxigraph writes); 404 for a named graph that holds nothing."""
    store = snap.at(int(job["generation"]))
    name = job["graph"]
    target = None if name is None else ox.DefaultGraph() if name == "" else ox.NamedNode(name)
    fmt = ox.RdfFormat.from_media_type(job["format"])
    limit = int(job["max_results"])
    found = list(itertools.islice(store.quads(graph=target), limit + 1))  # type: ignore[arg-type]
    if len(found) > limit:
        return {"status": 422, "message": f"result has more than {limit} rows/triples (the limit)"}, b""
    if not found and name:
        return {"status": 404, "message": f"no graph {name}"}, b""
    items = found if name is None and fmt.supports_datasets else [q.triple for q in found]
    pretty = fmt in (ox.RdfFormat.TURTLE, ox.RdfFormat.TRIG)
    data = ox.serialize(items, format=fmt, prefixes=results.prefixes_for(items) if pretty else None)
    return {"status": 200, "media_type": fmt.media_type, "kind": "graph", "count": len(found)}, data or b""


_JOBS = {"query": _query, "check_update": _check_update, "graph": _graph}


def _stale(exc: BaseException) -> bool:
    """Whether a failure is the snapshot's files having been compacted away by the writer
    (RocksDB says "No such file" as an OSError or as a "Corruption" RuntimeError)."""
    return isinstance(exc, OSError) or (isinstance(exc, RuntimeError) and "No such file" in str(exc))


def _run(snap: _Snapshot, job: dict[str, Any]) -> tuple[dict[str, Any], bytes]:
    """The job, once more on a freshly opened snapshot if the first went stale under a write."""
    try:
        return _JOBS[job["op"]](snap, job)
    except Exception as exc:
        if not _stale(exc):
            raise
        snap.drop()
    return _JOBS[job["op"]](snap, job)


def answer(snap: _Snapshot, job: dict[str, Any]) -> tuple[dict[str, Any], bytes]:
    """The reply to one job; failures become an error status, never an exception."""
    try:
        return _run(snap, job)
    except results.QueryLimitError as exc:
        return {"status": 503 if exc.kind == "timeout" else 422, "message": str(exc)}, b""
    except BimlocError as exc:
        return {"status": 400, "message": str(exc)}, b""
    except MemoryError:
        return {"status": 503, "message": "query ran out of the worker's memory limit", "exit": True}, b""
    except Exception as exc:
        if not _stale(exc):
            return {"status": 500, "message": f"query failed in the engine ({type(exc).__name__})"}, b""
        snap.drop()  # stale twice in a row (a busy writer): reopen next time
        return {"status": 503, "message": f"store read failed, try again ({type(exc).__name__})"}, b""
    except BaseException as exc:  # pyo3's PanicException: the engine's state is unknown, so stop
        if isinstance(exc, KeyboardInterrupt | SystemExit):
            raise
        return {"status": 500, "message": f"the engine panicked ({type(exc).__name__})", "exit": True}, b""


def serve_jobs(conn: Connection, location: str, cfg: dict[str, Any], generation: int) -> None:
    """A worker's whole life: limits, network block, the snapshot (labelled with the store
    generation read before opening it), then one job at a time until EOF."""
    from bimloc.query.sandbox import block_network

    try:
        if cfg["memory_mb"]:
            cap = cfg["memory_mb"] * 1024 * 1024
            resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
        if not cfg["allow_service"]:  # LOAD is never run here (updates run in the server)
            block_network()
        snap = _Snapshot(location, cfg)
        snap.at(generation)
    except BaseException as exc:
        conn.send_bytes(encode({"ready": False, "error": str(exc)}))
        return
    conn.send_bytes(encode({"ready": True}))
    import json

    while True:
        try:
            job = json.loads(conn.recv_bytes())
        except (EOFError, OSError):
            return
        header, data = answer(snap, job)
        conn.send_bytes(encode(header, data))
        if header.get("exit"):
            return
