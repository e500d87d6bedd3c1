"""``bimloc serve``: the SPARQL 1.1 Protocol over the store this process owns, plus small JSON
routes for the robot query, the storeys and feature switches.

Security model (SECURITY.md):

- users' SPARQL text is parsed and run only in worker processes (:mod:`bimloc.query.workers`)
  that cannot open network sockets, are killed at the time limit and replaced when they die;
  ``SERVICE``/``LOAD`` are refused on rdflib's parse of the text (:mod:`bimloc.query.guard`);
- updates and switches need ``Authorization: Bearer TOKEN`` (constant-time compare); an update
  is checked by a worker first, then run here on the read-write store, one at a time;
- the JSON routes run only queries bimloc wrote (values bound as terms), in-process, so the
  robot's ``/api/near`` keeps its spatial index and never waits for a worker;
- on the event loop only bounded, linear work: reading the capped body, UTF-8, form decoding;
- every response gets ``nosniff`` and the CSP, ``Host`` must be allow-listed, foreign
  a foreign ``Origin`` is refused unless listed for CORS, and error messages name no paths.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import threading
import time
from collections.abc import AsyncIterator, Callable
from concurrent.futures import ThreadPoolExecutor
from contextlib import asynccontextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs

import pyoxigraph as ox
from starlette.applications import Starlette
from starlette.middleware import Middleware
from starlette.middleware.cors import CORSMiddleware
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.requests import Request
from starlette.responses import JSONResponse, PlainTextResponse, Response
from starlette.routing import BaseRoute, Route

from bimloc import ontology
from bimloc.core import config
from bimloc.core.errors import BimlocError
from bimloc.query import results, sandbox, sparqltext
from bimloc.query.changes import ChangeLog, FeedConfig
from bimloc.query.fleet import batch_writer, fleet_routes
from bimloc.query.httpedge import SameOrigin, SecurityHeaders
from bimloc.query.index import map_index
from bimloc.query.store import GraphStore, OwnedStore
from bimloc.query.webapp import web_routes
from bimloc.query.workers import PoolConfig, QueryPool, WorkerError
from bimloc.query.writes import URGENT, WriteQueue

SOLUTION_TYPES = {
    "application/sparql-results+json": "json",
    "application/json": "json",
    "application/sparql-results+xml": "xml",
    "application/xml": "xml",
    "text/csv": "csv",
    "text/tab-separated-values": "tsv",
}
_MAX_FORM_FIELDS = 20
_UPDATE_PARSE_BYTES = 32_000
GRAPH_TYPES = {
    "text/turtle": "ttl",
    "application/n-triples": "nt",
    "text/plain": "nt",
    "application/rdf+xml": "xml",
    "application/ld+json": "json",
}


@dataclass(frozen=True, slots=True)
class ServerConfig:
    """``bimloc serve``'s settings (``[serve]`` of ``bimloc.toml`` or ``--config``, then the
    command's options): where it listens, who may write, and the limits that keep one request
    from taking the whole server."""

    host: str = "127.0.0.1"
    port: int = 7878
    update_token: str | None = None
    timeout_s: float = 10.0
    max_results: int = 100_000
    cors_origins: tuple[str, ...] = ()
    max_body_bytes: int = 1_000_000  # SPARQL requests
    max_data_bytes: int = 512_000_000  # a token holder's request: a Graph Store upload, an update
    body_timeout_s: float = 10.0  # a client slower than this sending its body is cut off
    header_timeout_s: float = 10.0  # ... or sending its request line and headers
    workers: int = 2  # query worker processes (users' SPARQL)
    worker_memory_mb: int = 2048  # address-space cap of each worker
    max_depth: int = 64  # bracket nesting allowed in users' SPARQL
    local_threads: int = 4  # threads for the JSON routes' own queries
    allowed_hosts: tuple[str, ...] = ()  # Host header names; default: the bound address
    allow_load: bool = False
    allow_service: bool = False
    max_batch_bytes: int = 16_000_000  # an association batch once decompressed (/api/batch)
    feed_clients: int = 256  # change feeds (/api/changes) open at once, beside the 200 requests
    feed_heartbeat_s: float = 15.0  # a feed's keep-alive comment when nothing changed
    feed_max_s: float = 3600.0  # a feed ends after this long (clients resume with Last-Event-ID)

    def hosts(self) -> list[str]:
        """The Host names accepted: the configured ones, else the bound address (and
        ``localhost`` when that is a loopback address)."""
        if self.allowed_hosts:
            return list(self.allowed_hosts)
        out = [self.host]
        if self.host in ("127.0.0.1", "::1", "localhost"):
            out += ["127.0.0.1", "localhost"]
        return sorted(set(out))

    @classmethod
    def from_toml(cls, path: str | Path | None = None) -> ServerConfig:
        """The defaults, overridden by ``[serve]`` of ``bimloc.toml`` and by the file at
        ``path`` (its ``[serve]`` table); unknown keys and wrong types are refused."""
        return config.load(cls, "serve", path)


class HttpError(Exception):
    """An error answer: its status, the message the client sees, and extra headers."""

    def __init__(self, status: int, message: str, headers: dict[str, str] | None = None) -> None:
        super().__init__(message)
        self.status = status
        self.headers = headers or {}


def negotiate(accept: str, table: dict[str, str], default: str) -> str:
    """The format for the best media type of an Accept header that we can produce."""
    best: tuple[float, int, str] | None = None
    for i, part in enumerate(accept.split(",")):
        bits = [b.strip() for b in part.split(";")]
        mt = bits[0].lower()
        q = 1.0
        for b in bits[1:]:
            if b.startswith("q="):
                try:
                    q = float(b[2:])
                except ValueError:
                    q = 0.0
        fmt = table.get(mt) or (default if mt in ("*/*", "application/*", "text/*", "") else None)
        if fmt and q > 0 and (best is None or (q, -i) > (best[0], best[1])):
            best = (q, -i, fmt)
    if best is None:
        raise HttpError(406, f"cannot produce any of: {accept} (offer: {', '.join(table)})")
    return best[2]


class Endpoint:
    """The app's state: the one store object (so switches are seen by the next robot query),
    the query worker pool for users' SPARQL, threads for bimloc's own queries, a write lock.

    The store must be an on-disk :class:`~bimloc.query.store.OwnedStore` opened read-write:
    the workers open its directory read-only, and the Graph Store routes need its writes that
    record a batch id."""

    def __init__(self, store: GraphStore, cfg: ServerConfig) -> None:
        if (
            not isinstance(store, OwnedStore)
            or store.generation is None
            or store.location == ":memory:"
            or store.read_only
        ):
            raise BimlocError(
                "the endpoint serves an on-disk store it owns read-write (its query workers open it read-only)"
            )
        self.store: OwnedStore = store
        self.cfg = cfg
        self.pool = QueryPool(
            store.location,
            PoolConfig(cfg.workers, cfg.worker_memory_mb, cfg.max_depth, cfg.allow_service, cfg.allow_load),
            self.generation,
        )
        self.pool.start()
        self.local = ThreadPoolExecutor(max_workers=cfg.local_threads, thread_name_prefix="bimloc-query")
        self.busy = 0  # local jobs submitted and not finished (running or queued)
        self.overdue: set[int] = set()  # local jobs whose client already got its 503, still running
        self.busy_lock = threading.Lock()
        self.write_lock = threading.Lock()  # the writer thread's, and for tests holding writes back
        self.writes = WriteQueue()
        self.batches = batch_writer(self)  # association batches, committed in groups
        self.changes = ChangeLog()
        self.feed = FeedConfig(cfg.feed_clients, cfg.feed_heartbeat_s, cfg.feed_max_s)
        self.network_blocked = False  # this process's own block (set once seen; it cannot be lifted)

    def close(self) -> None:
        self.writes.close()
        self.pool.close()
        self.local.shutdown(wait=False, cancel_futures=True)

    # -- users' SPARQL: in a worker process ------------------------------------------------
    async def in_worker(self, job: dict[str, Any]) -> tuple[dict[str, Any], bytes]:
        try:
            header, data = await self.pool.run(job, self.cfg.timeout_s)
        except WorkerError as exc:
            raise HttpError(exc.status, str(exc)) from None
        if header.get("status") != 200:
            raise HttpError(int(header.get("status", 500)), str(header.get("message", "query failed")))
        return header, data

    def generation(self) -> int:
        return int(self.store.generation or 0)

    # -- updates: checked in a worker, run here ----------------------------------------------
    def parse_update(self, text: str) -> bool:
        """Whether a worker must check the update on rdflib's parse. Always, unless this process
        is network-blocked (``serve``), where SERVICE/LOAD cannot reach the network anyway and
        only updates up to ``_UPDATE_PARSE_BYTES`` are parsed: rdflib needs seconds for a
        256 kB ``INSERT DATA`` (a localizer batch)."""
        if len(text) <= _UPDATE_PARSE_BYTES:
            return True
        if not self.network_blocked:
            self.network_blocked = sandbox.network_blocked()
        return not self.network_blocked

    def update(self, text: str) -> None:
        try:
            self.store.update(text)
        except PermissionError:  # the network block stopped a SERVICE or LOAD; nothing was written
            raise HttpError(
                400, "this update tried to reach the network (SERVICE or LOAD), which is blocked"
            ) from None

    # -- bimloc's own queries: in-process threads --------------------------------------------
    async def run_local(self, fn: Callable[[results.Limits], Any]) -> Any:
        """Run ``fn(limits)`` on a thread; answer 503 at the deadline whatever it does. Only for
        queries bimloc wrote (they cannot be cancelled, but they are bounded by the data)."""
        with self.busy_lock:
            if len(self.overdue) >= self.cfg.workers:
                raise HttpError(
                    503,
                    "all threads for the map routes are held by queries past their time limit; try again later",
                    {"Retry-After": str(max(int(self.cfg.timeout_s), 1))},
                )
            self.busy += 1
        limits = results.Limits.of(self.cfg.timeout_s, self.cfg.max_results)
        job = id(limits)
        fut = asyncio.get_running_loop().run_in_executor(self.local, self._counted, fn, limits, job)
        try:
            return await asyncio.wait_for(asyncio.shield(fut), timeout=self.cfg.timeout_s)
        except asyncio.TimeoutError:
            fut.add_done_callback(lambda f: f.cancelled() or f.exception())  # nobody awaits it now
            with self.busy_lock:
                if not fut.done():
                    self.overdue.add(job)
            raise HttpError(503, f"query exceeded its time limit of {self.cfg.timeout_s:g} s") from None

    def _counted(self, fn: Callable[[results.Limits], Any], limits: results.Limits, job: int) -> Any:
        failure: BaseException | None = None
        try:
            limits.check_time()  # waited in the queue past its deadline: do not start
            return fn(limits)
        except Exception as exc:
            # pyoxigraph results must be dropped on the thread that made them: cut the
            # exception loose from the frames (and the result iterators they hold) here.
            exc.__traceback__ = exc.__context__ = exc.__cause__ = None
            failure = exc
        finally:
            with self.busy_lock:
                self.busy -= 1
                self.overdue.discard(job)
        raise failure

    async def run_write(
        self,
        fn: Callable[[], Any],
        change: Callable[[Any], dict[str, Any] | None] | None = None,
        priority: int = URGENT,
    ) -> Any:
        """Run the write ``fn`` alone (one writer at a time, :mod:`bimloc.query.writes`: an
        ``URGENT`` write before any ``BULK`` one queued); ``change(result)`` describes it for
        the change feed (``{"kind": ..., ...}``, or None: nothing robots care about), published
        after the commit and before the next write, so the feed's order is the commit order. The
        event carries when the write was queued and started (s since the epoch, UTC) beside its
        commit time, so a client can tell a write that waited from one that was slow."""

        queued = time.time()

        def locked() -> Any:
            with self.write_lock:
                started = time.time()
                out = fn()
                event = change(out) if change is not None else None
                if event is not None:
                    self.changes.publish(self.generation(), **event, queued=queued, started=started)
                return out

        return await asyncio.wrap_future(self.writes.submit(locked, priority))

    # -- request checks ---------------------------------------------------------------------
    def has_token(self, request: Request) -> bool:
        """Whether the request carries the update token (compared in constant time)."""
        token = self.cfg.update_token
        if not token:
            return False
        scheme, _, value = request.headers.get("authorization", "").partition(" ")
        return scheme.lower() == "bearer" and hmac.compare_digest(value.strip().encode(), token.encode())

    def authorize(self, request: Request) -> None:
        """Refuse a write: 403 when the endpoint has no update token, 401 without the right one."""
        if not self.cfg.update_token:
            raise HttpError(403, "this endpoint is read-only (start it with --update-token to allow updates)")
        if not self.has_token(request):
            raise HttpError(401, "updates need Authorization: Bearer TOKEN", {"WWW-Authenticate": "Bearer"})

    def public(self, message: str, request: Request) -> str:
        """``message`` as a client may see it: the store's path only for token holders."""
        if self.has_token(request):
            return message
        for path in {self.store.location, str(Path(self.store.location).resolve())}:
            message = message.replace(f"{path}: ", "").replace(path, "the store")
        return message

    async def body(self, request: Request, limit: int | None = None) -> bytes:
        """The request body: 413 past ``limit`` bytes (declared or sent), 408 when it takes the client
        longer than ``body_timeout_s`` to send."""
        limit = limit or self.cfg.max_body_bytes
        declared = request.headers.get("content-length")
        if declared is not None and declared.isdigit() and int(declared) > limit:
            raise HttpError(413, f"request body over the limit of {limit} bytes")

        async def read() -> bytes:
            parts, size = [], 0
            async for chunk in request.stream():
                size += len(chunk)
                if size > limit:
                    raise HttpError(413, f"request body over the limit of {limit} bytes")
                parts.append(chunk)
            return b"".join(parts)

        try:
            return await asyncio.wait_for(read(), timeout=self.cfg.body_timeout_s)
        except asyncio.TimeoutError:
            raise HttpError(408, f"request body not received within {self.cfg.body_timeout_s:g} s") from None


def _error(exc: Exception) -> tuple[int, str, dict[str, str]]:
    if isinstance(exc, HttpError):
        return exc.status, str(exc), exc.headers
    if isinstance(exc, results.QueryLimitError):
        return (503 if exc.kind == "timeout" else 422), str(exc), {}
    return 400, str(exc), {}


def _guard(ep: Endpoint, handler: Callable) -> Callable:
    """The handler with its errors as plain-text answers, paths hidden from clients without a token."""

    async def wrapped(request: Request) -> Response:
        try:
            return await handler(request)
        except (HttpError, BimlocError) as exc:
            status, message, headers = _error(exc)
            return PlainTextResponse(ep.public(message, request) + "\n", status_code=status, headers=headers)

    return wrapped


Params = dict[str, list[str]]


async def _operation(ep: Endpoint, request: Request) -> tuple[str, str, Params]:
    """("query"|"update"|"describe", text, protocol parameters) from a SPARQL 1.1 Protocol
    request; a GET without a query asks for the service description."""
    url_params: Params = {k: request.query_params.getlist(k) for k in request.query_params}
    if request.method == "GET":
        if "update" in url_params:
            raise HttpError(405, "updates must be POSTed")
        if "query" not in url_params:
            return "describe", "", url_params
        return "query", url_params["query"][-1], url_params
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    # a token holder's update may carry a whole model (a remote commit is one update request)
    raw = await ep.body(request, ep.cfg.max_data_bytes if ep.has_token(request) else None)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise HttpError(400, "request body is not UTF-8") from None
    if ctype == "application/sparql-query":
        return "query", text, url_params
    if ctype == "application/sparql-update":
        return "update", text, url_params
    if ctype == "application/x-www-form-urlencoded":
        try:
            form = parse_qs(text, keep_blank_values=True, max_num_fields=_MAX_FORM_FIELDS)
        except ValueError:
            raise HttpError(400, f"more than {_MAX_FORM_FIELDS} form fields") from None
        for key in ("query", "update"):
            if key in form:
                if len(form[key]) != 1:
                    raise HttpError(400, f"exactly one {key} parameter is allowed")
                return key, form[key][0], form
        raise HttpError(400, "missing query or update parameter")
    raise HttpError(415, f"unsupported content type {ctype!r}")


def _graphs(params: Params, name: str) -> tuple[str, ...] | None:
    """The IRIs of a repeated dataset parameter (``None`` when absent), checked as IRIs."""
    if name not in params:
        return None
    for iri in params[name]:
        try:
            ox.NamedNode(iri)
        except ValueError:
            raise HttpError(400, f"{name} is not an IRI: {iri[:80]!r}") from None
    return tuple(params[name])


def _describe(ep: Endpoint, request: Request) -> Response:
    from bimloc.query import service

    base = str(request.url.replace(query="", fragment="")).rstrip("/")
    data_url = base.rsplit("/", 1)[0] + "/data"
    fmt = negotiate(request.headers.get("accept", "*/*"), GRAPH_TYPES, "ttl")
    triples = service.description(base, data_url, bool(ep.cfg.update_token))
    rdf = results.GRAPH_FORMATS[fmt]
    data = ox.serialize(
        triples, format=rdf, prefixes={"sd": service.SD} if rdf == ox.RdfFormat.TURTLE else None
    )
    return Response(data, media_type=rdf.media_type, headers={"Vary": "Accept"})


def _formats(request: Request) -> tuple[dict[str, str | None], dict[str, str]]:
    """The result format for each kind of result (solutions, graph) the client accepts, and
    the 406 message for a kind it does not: the query's form is known only once it is parsed."""
    wanted = request.query_params.get("format")
    accept = request.headers.get("accept", "*/*")
    formats: dict[str, str | None] = {}
    refusals: dict[str, str] = {}
    for kind, table, default in (("solutions", SOLUTION_TYPES, "json"), ("graph", GRAPH_TYPES, "ttl")):
        try:
            formats[kind] = wanted if wanted in table.values() else negotiate(accept, table, default)
        except HttpError as exc:
            formats[kind], refusals[kind] = None, str(exc)
    return formats, refusals


def sparql_route(ep: Endpoint) -> Callable:
    async def sparql(request: Request) -> Response:
        op, text, params = await _operation(ep, request)
        if op == "describe":
            return _describe(ep, request)
        if op == "update":
            ep.authorize(request)
            using = _graphs(params, "using-graph-uri"), _graphs(params, "using-named-graph-uri")
            text = sparqltext.with_using(text, *using)
            await ep.in_worker({"op": "check_update", "text": text, "parse": ep.parse_update(text)})
            await ep.run_write(lambda: ep.update(text), lambda _: {"kind": "update"})
            return Response(status_code=204)
        formats, refusals = _formats(request)
        job = {
            "op": "query",
            "text": text,
            "generation": ep.generation(),
            "formats": formats,
            "refusals": refusals,
            "max_results": ep.cfg.max_results,
            "dataset": {
                "default": _graphs(params, "default-graph-uri"),
                "named": _graphs(params, "named-graph-uri"),
            },
        }
        header, data = await ep.in_worker(job)
        return Response(data, media_type=header["media_type"], headers={"Vary": "Accept"})

    return sparql


def _float(request: Request, name: str, default: float | None = None) -> float:
    raw = request.query_params.get(name)
    if raw is None:
        if default is None:
            raise HttpError(400, f"missing parameter {name}")
        return default
    try:
        value = float(raw)
    except ValueError:
        raise HttpError(400, f"parameter {name} is not a number: {raw[:40]!r}") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise HttpError(400, f"parameter {name} must be finite")
    return value


def _toggle_json(t: Any) -> dict[str, Any]:
    return {"activity": t.activity, "action": t.action, "sensor": t.sensor, "features": list(t.features)}


def _toggled(t: Any) -> dict[str, Any] | None:
    return {"kind": "toggle", **_toggle_json(t)} if t.features else None


def api_routes(ep: Endpoint) -> list[BaseRoute]:
    from bimloc.query import toggle

    async def near(request: Request) -> Response:
        from bimloc.query import map as query_map

        storey = request.query_params.get("storey")
        if not storey:
            raise HttpError(400, "missing parameter storey")
        x, y = _float(request, "x"), _float(request, "y")
        radius = _float(request, "radius", 6.0)
        if not 0 <= radius <= 10_000:
            raise HttpError(400, "radius must be within 0..10000 m")
        sensor = request.query_params.get("sensor", "lidar2d")
        t0 = time.perf_counter()
        if query_map.near_is_cached(ep.store, sensor):  # answered here: no hop to a thread and back
            found = query_map.near(ep.store, storey, x, y, radius, sensor)
        else:  # an index or a perceivable set to build first (a scan): on a thread
            found = await ep.run_local(lambda _l: query_map.near(ep.store, storey, x, y, radius, sensor))
        rows = results.feature_rows_json(found, x, y)
        tail = json.dumps({"count": len(found), "ms": (time.perf_counter() - t0) * 1e3})[1:]
        return Response(f'{{"features":{rows},{tail}'.encode(), media_type="application/json")

    async def storeys(_request: Request) -> Response:
        q = (
            ontology.sparql_prefixes()
            + """SELECT ?storey ?label ?crs ?elevation (COUNT(DISTINCT ?f) AS ?features) WHERE {
  ?storey a bot:Storey ; blc:crs ?crs .
  OPTIONAL { ?storey rdfs:label ?label } OPTIONAL { ?storey blc:elevation ?elevation }
  OPTIONAL { ?f blc:inStorey ?storey ; a blc:ObjectFeatureRepresentation }
} GROUP BY ?storey ?label ?crs ?elevation ORDER BY ?elevation ?label"""
        )
        rows = await ep.run_local(lambda _l: ep.store.select(q))
        out = [
            {
                k: (float(v.value) if k == "elevation" else int(v.value) if k == "features" else v.value)
                for k, v in r.items()
            }
            for r in rows
        ]
        return JSONResponse(out)

    async def features(request: Request) -> Response:
        sel = toggle.parse_selection(
            request.query_params.getlist("feature"), request.query_params.get("class"), None
        )
        sensor = request.query_params.get("sensor", "lidar2d")
        rows = await ep.run_local(lambda _l: toggle.list_features(ep.store, sensor, sel))
        return JSONResponse([{k: v.value for k, v in r.items()} for r in rows])

    async def payload(request: Request) -> dict[str, Any]:
        ep.authorize(request)
        try:
            data = json.loads((await ep.body(request)).decode("utf-8") or "{}")
        except UnicodeDecodeError:
            raise HttpError(400, "body is not UTF-8") from None
        except json.JSONDecodeError as exc:
            raise HttpError(400, f"body is not JSON: {exc}") from None
        except RecursionError:
            raise HttpError(400, "body is nested too deeply") from None
        if not isinstance(data, dict):
            raise HttpError(400, "body must be a JSON object")
        return data

    def _strings(data: dict[str, Any], key: str) -> list[str]:
        v = data.get(key, [])
        if not isinstance(v, list) or not all(isinstance(s, str) for s in v):
            raise HttpError(400, f"{key} must be a list of strings")
        return v

    def toggle_route(action: str) -> Callable:
        async def handler(request: Request) -> Response:
            data = await payload(request)
            cls = data.get("class")
            if cls is not None and not isinstance(cls, str):
                raise HttpError(400, "class must be a string")
            sel = toggle.parse_selection(_strings(data, "features"), cls, None)
            sensor = str(data.get("sensor", "lidar2d"))
            agent = str(data.get("agent") or "http")
            t = await ep.run_write(
                lambda: toggle.switch(ep.store, action, sel, sensor=sensor, agent=agent), _toggled
            )
            return JSONResponse(_toggle_json(t))

        return handler

    async def undo(request: Request) -> Response:
        data = await payload(request)
        act = data.get("activity")
        t = await ep.run_write(
            lambda: toggle.undo(ep.store, str(act) if act else None, agent=str(data.get("agent") or "http")),
            _toggled,
        )
        return JSONResponse(_toggle_json(t))

    return [
        Route("/api/near", _guard(ep, near), methods=["GET"]),
        Route("/api/storeys", _guard(ep, storeys), methods=["GET"]),
        Route("/api/features", _guard(ep, features), methods=["GET"]),
        Route("/api/features/disable", _guard(ep, toggle_route("disable")), methods=["POST"]),
        Route("/api/features/enable", _guard(ep, toggle_route("enable")), methods=["POST"]),
        Route("/api/features/undo", _guard(ep, undo), methods=["POST"]),
        *fleet_routes(ep),
    ]


def create_app(store: GraphStore, cfg: ServerConfig = ServerConfig()) -> Starlette:
    """The ASGI app over ``store`` (the same object all requests share). Starts the query
    workers now; they stop with the app (its lifespan) or :meth:`Endpoint.close`."""
    from bimloc.query.graphstore import gsp_routes

    ep = Endpoint(store, cfg)
    routes: list[BaseRoute] = [
        Route("/sparql", _guard(ep, sparql_route(ep)), methods=["GET", "POST"]),
        *api_routes(ep),
        *gsp_routes(ep, _guard),
    ]
    routes.extend(web_routes())
    middleware = [
        Middleware(SecurityHeaders),
        Middleware(TrustedHostMiddleware, allowed_hosts=cfg.hosts(), www_redirect=False),
        Middleware(SameOrigin, allowed=cfg.cors_origins),
    ]
    if cfg.cors_origins:
        middleware.append(
            Middleware(
                CORSMiddleware,
                allow_origins=list(cfg.cors_origins),
                allow_methods=["GET", "HEAD", "POST", "PUT", "DELETE"],
                allow_headers=["Authorization", "Content-Type", "Accept"],
            )
        )

    @asynccontextmanager
    async def lifespan(_app: Starlette) -> AsyncIterator[None]:
        try:
            yield
        finally:
            ep.close()

    app = Starlette(routes=routes, middleware=middleware, lifespan=lifespan)
    app.state.endpoint = ep
    return app


def serve(store: GraphStore, cfg: ServerConfig) -> None:
    """Run until interrupted (uvicorn); the store is flushed and closed on the way out.

    The listening socket is bound first, then this process blocks its own network access
    (inherited by every process it starts: the workers' fork server, the workers), then the
    app starts. Refuses to start (``SandboxError``) when the block cannot be installed, unless
    ``SERVICE``/``LOAD`` were allowed, which need the network by definition."""
    from bimloc.core.progress import bars
    from bimloc.query import httpedge

    open_net = cfg.allow_service or cfg.allow_load
    sock = httpedge.bind(cfg.host, cfg.port)
    if not open_net:
        sandbox.block_network()
    app = create_app(store, cfg)
    try:
        # the index before the first robot query waits for it (a minute on a large store)
        with bars() as progress:
            progress("building the spatial index")
            map_index(store)
        mode = "read-write (token)" if cfg.update_token else "read-only"
        print(f"bimloc serve: {store.location} on http://{cfg.host}:{cfg.port}/sparql ({mode})", flush=True)
        if open_net:
            print("bimloc serve: warning: SERVICE/LOAD allowed, so queries can reach the network", flush=True)
        if cfg.host in ("0.0.0.0", "::") and not cfg.allowed_hosts:
            print("bimloc serve: note: name the Host clients use with --allowed-host (else 400)", flush=True)
        httpedge.run(app, sock, cfg.header_timeout_s, extra_connections=cfg.feed_clients)
    finally:
        app.state.endpoint.close()
        store.close()
