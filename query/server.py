"""``bimloc serve``: the SPARQL 1.1 Protocol over the store this process owns, plus small JSON
routes for the robot query, the storeys and feature switches.

Security model (SECURITY.md): read-only unless started with an update token; updates and
switches need ``Authorization: Bearer TOKEN`` (constant-time compare); loopback by default; no
CORS unless origins are given; ``LOAD`` and ``SERVICE`` refused unless enabled; request bodies
capped; queries limited in time and result size.

Limits, honestly: pyoxigraph cannot cancel a query. Each query runs in a worker thread and
streams its rows through a sink that stops it at the deadline or the row limit. The client gets
its 503 at the deadline in every case; a query that computes long *before its first row*
(ORDER BY/GROUP BY/COUNT over a huge join) keeps its worker until that row appears. Workers
are few and counted: when all are held by such queries, new queries get 503 at once instead of
queueing. Updates are never abandoned halfway: they run to their commit (token holders only).
"""

from __future__ import annotations

import asyncio
import hmac
import json
import threading
import time

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs

from starlette.applications import Starlette
from starlette.middleware import Middleware
from starlette.middleware.cors import CORSMiddleware
from starlette.requests import Request
from starlette.responses import JSONResponse, PlainTextResponse, Response
from starlette.routing import BaseRoute, Route

from bimloc import ontology as O
from bimloc.errors import BimlocError
from bimloc.query import results as R
from bimloc.query.index import map_index
from bimloc.query.sparqltext import query_form, refuse_remote_access
from bimloc.query.store import EmbeddedStore, GraphStore
from bimloc.query.webapp import web_routes

SOLUTION_TYPES = {
    "application/sparql-results+json": "json",
    "application/json": "json",
    "application/sparql-results+xml": "xml",
    "application/xml": "xml",
    "text/csv": "csv",
    "text/tab-separated-values": "tsv",
}
GRAPH_TYPES = {
    "text/turtle": "ttl",
    "application/n-triples": "nt",
    "text/plain": "nt",
    "application/rdf+xml": "xml",
    "application/ld+json": "json",
}


@dataclass(frozen=True, slots=True)
class ServerConfig:
    host: str = "127.0.0.1"
    port: int = 7878
    update_token: str | None = None
    timeout_s: float = 10.0
    max_results: int = 100_000
    cors_origins: tuple[str, ...] = ()
    max_body_bytes: int = 1_000_000
    body_timeout_s: float = 10.0  # a client slower than this sending its request is cut off
    workers: int = 4
    allow_load: bool = False
    allow_service: bool = False

    @classmethod
    def from_toml(cls, path: str | Path) -> ServerConfig:
        """The ``[serve]`` table of a TOML file (unknown keys are an error, not ignored)."""
        try:
            table = tomllib.loads(Path(path).read_text(encoding="utf-8")).get("serve", {})
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise BimlocError(f"cannot read server config: {exc}", path) from None
        known = {f.name for f in fields(cls)}
        if bad := set(table) - known:
            raise BimlocError(f"unknown [serve] keys: {', '.join(sorted(bad))}", path)
        if "cors_origins" in table:
            table["cors_origins"] = tuple(table["cors_origins"])
        return cls(**table)


class HttpError(Exception):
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
    a bounded worker pool and a write lock."""

    def __init__(self, store: GraphStore, cfg: ServerConfig) -> None:
        self.store = store
        self.cfg = cfg
        self.pool = ThreadPoolExecutor(max_workers=cfg.workers, thread_name_prefix="bimloc-query")
        self.busy = 0  # query jobs submitted and not finished (running or queued)
        self.overdue: set[int] = set()  # jobs whose client already got its 503, still running
        self.busy_lock = threading.Lock()
        self.write_lock = threading.Lock()

    # -- running work off the event loop --------------------------------------------------
    async def run_query(self, fn: Callable[[R.Limits], Any]) -> Any:
        """Run ``fn(limits)`` on a worker; answer 503 at the deadline whatever it does."""
        with self.busy_lock:
            if len(self.overdue) >= self.cfg.workers:
                raise HttpError(
                    503,
                    "all query workers are held by queries past their time limit (pyoxigraph "
                    "cannot cancel a query); try again later",
                    {"Retry-After": str(max(int(self.cfg.timeout_s), 1))},
                )
            self.busy += 1
        limits = R.Limits.of(self.cfg.timeout_s, self.cfg.max_results)
        job = id(limits)
        fut = asyncio.get_running_loop().run_in_executor(self.pool, self._counted, fn, limits, job)
        try:
            return await asyncio.wait_for(asyncio.shield(fut), timeout=self.cfg.timeout_s)
        except TimeoutError:
            fut.add_done_callback(lambda f: f.cancelled() or f.exception())  # nobody awaits it now
            with self.busy_lock:
                if not fut.done():
                    self.overdue.add(job)
            raise HttpError(503, f"query exceeded its time limit of {self.cfg.timeout_s:g} s") from None

    def _counted(self, fn: Callable[[R.Limits], Any], limits: R.Limits, job: int) -> Any:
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

    async def run_write(self, fn: Callable[[], Any]) -> Any:
        def locked() -> Any:
            with self.write_lock:
                return fn()

        return await asyncio.get_running_loop().run_in_executor(None, locked)

    # -- request checks ---------------------------------------------------------------------
    def authorize(self, request: Request) -> None:
        token = self.cfg.update_token
        if not token:
            raise HttpError(403, "this endpoint is read-only (start it with --update-token to allow updates)")
        given = request.headers.get("authorization", "")
        scheme, _, value = given.partition(" ")
        ok = scheme.lower() == "bearer" and hmac.compare_digest(value.strip().encode(), token.encode())
        if not ok:
            raise HttpError(401, "updates need Authorization: Bearer TOKEN", {"WWW-Authenticate": "Bearer"})

    async def body(self, request: Request) -> bytes:
        limit = self.cfg.max_body_bytes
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
        except TimeoutError:
            raise HttpError(408, f"request body not received within {self.cfg.body_timeout_s:g} s") from None


def _error(exc: Exception) -> Response:
    if isinstance(exc, HttpError):
        return PlainTextResponse(str(exc) + "\n", status_code=exc.status, headers=exc.headers)
    if isinstance(exc, R.QueryLimitError):
        status = 503 if exc.kind == "timeout" else 422
        return PlainTextResponse(str(exc) + "\n", status_code=status)
    return PlainTextResponse(str(exc) + "\n", status_code=400)


def _guard(handler: Callable) -> Callable:
    async def wrapped(request: Request) -> Response:
        try:
            return await handler(request)
        except (HttpError, BimlocError) as exc:
            return _error(exc)

    return wrapped


async def _operation(ep: Endpoint, request: Request) -> tuple[str, str]:
    """("query"|"update", text) from a SPARQL 1.1 Protocol request."""
    if request.method == "GET":
        params = request.query_params
        if "update" in params:
            raise HttpError(405, "updates must be POSTed")
        if "query" not in params:
            raise HttpError(400, "missing query parameter")
        return "query", params["query"]
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    raw = await ep.body(request)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise HttpError(400, "request body is not UTF-8") from None
    if ctype == "application/sparql-query":
        return "query", text
    if ctype == "application/sparql-update":
        return "update", text
    if ctype == "application/x-www-form-urlencoded":
        form = parse_qs(text, keep_blank_values=True)
        for key in ("query", "update"):
            if key in form:
                if len(form[key]) != 1:
                    raise HttpError(400, f"exactly one {key} parameter is allowed")
                return key, form[key][0]
        raise HttpError(400, "missing query or update parameter")
    raise HttpError(415, f"unsupported content type {ctype!r}")


def sparql_route(ep: Endpoint) -> Callable:
    async def sparql(request: Request) -> Response:
        op, text = await _operation(ep, request)
        if op == "update":
            ep.authorize(request)
            refuse_remote_access(text, ep.cfg.allow_load, ep.cfg.allow_service)
            await ep.run_write(lambda: ep.store.update(text))
            return Response(status_code=204)
        refuse_remote_access(text, ep.cfg.allow_load, ep.cfg.allow_service)
        graph = query_form(text) in ("CONSTRUCT", "DESCRIBE")
        table, default = (GRAPH_TYPES, "ttl") if graph else (SOLUTION_TYPES, "json")
        wanted = request.query_params.get("format")
        fmt = (
            wanted
            if wanted in table.values()
            else negotiate(request.headers.get("accept", "*/*"), table, default)
        )
        ser = await ep.run_query(lambda limits: R.evaluate(ep.store, text, fmt, limits=limits))
        return Response(ser.data, media_type=ser.media_type, headers={"Vary": "Accept"})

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


def api_routes(ep: Endpoint) -> list[BaseRoute]:
    from bimloc.query import toggle as T

    async def near(request: Request) -> Response:
        from bimloc.query import map as M

        storey = request.query_params.get("storey")
        if not storey:
            raise HttpError(400, "missing parameter storey")
        x, y = _float(request, "x"), _float(request, "y")
        radius = _float(request, "radius", 6.0)
        if not 0 <= radius <= 10_000:
            raise HttpError(400, "radius must be within 0..10000 m")
        sensor = request.query_params.get("sensor", "lidar2d")
        t0 = time.perf_counter()
        found = await ep.run_query(lambda _l: M.near(ep.store, storey, x, y, radius, sensor))
        rows = R.feature_rows(found, x, y)
        return JSONResponse({"features": rows, "count": len(rows), "ms": (time.perf_counter() - t0) * 1e3})

    async def storeys(_request: Request) -> Response:
        q = (
            O.sparql_prefixes()
            + """SELECT ?storey ?label ?crs ?elevation (COUNT(DISTINCT ?f) AS ?features) WHERE {
  ?storey a bot:Storey ; blc:crs ?crs .
  OPTIONAL { ?storey rdfs:label ?label } OPTIONAL { ?storey blc:elevation ?elevation }
  OPTIONAL { ?f blc:inStorey ?storey ; a blc:ObjectFeatureRepresentation }
} GROUP BY ?storey ?label ?crs ?elevation ORDER BY ?elevation ?label"""
        )
        rows = await ep.run_query(lambda _l: ep.store.query(q))
        out = [
            {
                k: (float(v.value) if k == "elevation" else int(v.value) if k == "features" else v.value)
                for k, v in r.items()
            }
            for r in rows
        ]
        return JSONResponse(out)

    async def features(request: Request) -> Response:
        sel = T.parse_selection(
            request.query_params.getlist("feature"), request.query_params.get("class"), None
        )
        sensor = request.query_params.get("sensor", "lidar2d")
        rows = await ep.run_query(lambda _l: T.list_features(ep.store, sensor, sel))
        return JSONResponse([{k: v.value for k, v in r.items()} for r in rows])

    async def payload(request: Request) -> dict[str, Any]:
        ep.authorize(request)
        try:
            data = json.loads(await ep.body(request) or b"{}")
        except json.JSONDecodeError as exc:
            raise HttpError(400, f"body is not JSON: {exc}") from None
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
            sel = T.parse_selection(_strings(data, "features"), cls, None)
            sensor = str(data.get("sensor", "lidar2d"))
            agent = str(data.get("agent") or "http")
            t = await ep.run_write(lambda: T.switch(ep.store, action, sel, sensor=sensor, agent=agent))
            return JSONResponse(
                {"activity": t.activity, "action": t.action, "sensor": t.sensor, "features": list(t.features)}
            )

        return handler

    async def undo(request: Request) -> Response:
        data = await payload(request)
        act = data.get("activity")
        t = await ep.run_write(
            lambda: T.undo(ep.store, str(act) if act else None, agent=str(data.get("agent") or "http"))
        )
        return JSONResponse(
            {"activity": t.activity, "action": t.action, "sensor": t.sensor, "features": list(t.features)}
        )

    return [
        Route("/api/near", _guard(near), methods=["GET"]),
        Route("/api/storeys", _guard(storeys), methods=["GET"]),
        Route("/api/features", _guard(features), methods=["GET"]),
        Route("/api/features/disable", _guard(toggle_route("disable")), methods=["POST"]),
        Route("/api/features/enable", _guard(toggle_route("enable")), methods=["POST"]),
        Route("/api/features/undo", _guard(undo), methods=["POST"]),
    ]


def create_app(store: GraphStore, cfg: ServerConfig = ServerConfig()) -> Starlette:
    """The ASGI app over ``store`` (the same object all requests share)."""
    ep = Endpoint(store, cfg)
    routes: list[BaseRoute] = [
        Route("/sparql", _guard(sparql_route(ep)), methods=["GET", "POST"]),
        *api_routes(ep),
    ]
    routes.extend(web_routes())
    middleware = []
    if cfg.cors_origins:
        middleware.append(
            Middleware(
                CORSMiddleware,
                allow_origins=list(cfg.cors_origins),
                allow_methods=["GET", "POST"],
                allow_headers=["Authorization", "Content-Type", "Accept"],
            )
        )
    app = Starlette(routes=routes, middleware=middleware)
    app.state.endpoint = ep
    return app


def serve(store: GraphStore, cfg: ServerConfig) -> None:
    """Run until interrupted (uvicorn); the store is flushed and closed on the way out."""
    import uvicorn

    app = create_app(store, cfg)
    if isinstance(store, EmbeddedStore):
        map_index(store)  # build the spatial index before the first robot query waits for it
    mode = "read-write (token)" if cfg.update_token else "read-only"
    print(f"bimloc serve: {store.location} on http://{cfg.host}:{cfg.port}/sparql ({mode})", flush=True)
    try:
        uvicorn.run(app, host=cfg.host, port=cfg.port, log_level="warning", timeout_keep_alive=5)
    finally:
        app.state.endpoint.pool.shutdown(wait=False, cancel_futures=True)
        store.close()
