"""The SPARQL 1.1 Graph Store HTTP Protocol at ``/data``, as Fuseki's ``/ds/data``.

``?graph=IRI`` names a graph, ``?default`` the store's own default graph, neither the whole
dataset (GET and POST only). GET/HEAD are answered by a query worker from its snapshot, like
every read of users' data; PUT/POST/DELETE need the update token and run on the server's
read-write store, one at a time, each as one transaction:

- PUT stages the body under a fresh graph name and swaps it in with one update
  (:meth:`GraphStore.replace_graphs`), so readers see the old graph or the new one, and a
  body that does not parse changes nothing; a graph that holds nothing yet is filled by one
  transactional load;
- POST is one transactional load; DELETE one ``DROP``.

A write may carry ``Idempotency-Key: ID`` (a batch id, 1-128 characters of
``[A-Za-z0-9._~:-]``, shared with ``/api/batch``): the id is recorded in the write's own
transaction (:mod:`bimloc.query.batch`), and a write whose id is already recorded changes
nothing and answers ``200`` with ``Idempotent-Replayed: true``, so a client that timed out can
send the same write again. With a key, a POST's body is parsed before it is stored (one
``extend``), not streamed into the store.

Bodies are parsed (pyoxigraph) on a write thread, never on the event loop, and are capped at
``max_data_bytes``.
"""

from __future__ import annotations

from collections.abc import Callable

import pyoxigraph as ox
from starlette.requests import Request
from starlette.responses import Response
from starlette.routing import BaseRoute, Route

from bimloc.query import batch
from bimloc.query.server import Endpoint, HttpError, negotiate
from bimloc.query.store import DEFAULT_GRAPH

_GRAPH_OUT = {
    "text/turtle": "text/turtle",
    "application/n-triples": "application/n-triples",
    "text/plain": "application/n-triples",
    "application/rdf+xml": "application/rdf+xml",
    "application/ld+json": "application/ld+json",
    "application/trig": "application/trig",
    "application/n-quads": "application/n-quads",
}
_DATASET_OUT = {
    k: v
    for k, v in _GRAPH_OUT.items()
    if v in ("application/trig", "application/n-quads", "application/ld+json")
}


def target(request: Request) -> str | None:
    """The graph a request names: an IRI, :data:`DEFAULT_GRAPH` for ``?default``, or ``None``
    for the whole dataset."""
    params = request.query_params
    if "graph" in params and "default" in params:
        raise HttpError(400, "give either ?graph=IRI or ?default, not both")
    if "default" in params:
        return DEFAULT_GRAPH
    if "graph" not in params:
        return None
    iri = params["graph"]
    try:
        ox.NamedNode(iri)
    except ValueError:
        raise HttpError(400, f"graph is not an absolute IRI: {iri[:80]!r}") from None
    if ":" not in iri:
        raise HttpError(400, f"graph is not an absolute IRI: {iri[:80]!r}")
    return iri


def body_format(request: Request, graph: str | None) -> ox.RdfFormat:
    """The RDF format of a write's body from its Content-Type (quads only for the dataset)."""
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    fmt = ox.RdfFormat.N_TRIPLES if ctype == "text/plain" else ox.RdfFormat.from_media_type(ctype)
    if fmt is None:
        raise HttpError(
            415,
            f"unsupported content type {ctype!r} (send Turtle, N-Triples, RDF/XML, JSON-LD, TriG or N-Quads)",
        )
    if graph is not None and fmt.supports_datasets and fmt != ox.RdfFormat.JSON_LD:
        raise HttpError(415, f"{ctype} holds quads: send it without ?graph/?default, to the dataset")
    return fmt


def _exists(ep: Endpoint, graph: str) -> bool:
    return graph == DEFAULT_GRAPH or next(iter(ep.store.quads(graph=ox.NamedNode(graph))), None) is not None


# A write's status, or REPLAYED when its Idempotency-Key was already applied (nothing done).
REPLAYED = 200


def _put(ep: Endpoint, graph: str, data: bytes, fmt: ox.RdfFormat, key: str | None) -> int:
    # A graph that holds nothing yet is filled by one transactional load (readers see it empty
    # or whole); one that holds data is swapped, so the old content stays until the new is in.
    if graph != DEFAULT_GRAPH and not _exists(ep, graph):
        return 201 if ep.store.load(data, fmt, graph, key) else REPLAYED
    try:
        done = ep.store.replace_graphs({graph: data}, fmt, key)
    except SyntaxError as exc:
        raise HttpError(400, f"body is not valid {fmt.name}: {exc}") from None
    return 204 if done else REPLAYED


def _post(ep: Endpoint, graph: str | None, data: bytes, fmt: ox.RdfFormat, key: str | None) -> int:
    existed = graph is None or _exists(ep, graph)
    done = ep.store.load(data, fmt, graph or None, key)
    return REPLAYED if not done else 204 if existed else 201


def _delete(ep: Endpoint, graph: str, key: str | None) -> int:
    if key is not None and ep.store.batch_applied(key):
        return REPLAYED  # dropped by the first attempt: not a 404
    if not _exists(ep, graph):
        raise HttpError(404, f"no graph {graph}")
    drop = "CLEAR DEFAULT" if graph == DEFAULT_GRAPH else f"DROP GRAPH {ox.NamedNode(graph)}"
    return 204 if ep.store.update(drop, None, key) else REPLAYED


def idempotency_key(request: Request) -> str | None:
    """The write's ``Idempotency-Key`` header (a batch id, :mod:`bimloc.query.batch`), if any."""
    key = request.headers.get("idempotency-key")
    if key is None:
        return None
    batch.batch_node(key)  # a bad key is a BimlocError: 400
    return key


def data_route(ep: Endpoint) -> Callable:
    async def data(request: Request) -> Response:
        graph = target(request)
        if request.method in ("GET", "HEAD"):
            table = _GRAPH_OUT if graph is not None else _DATASET_OUT
            default = "text/turtle" if graph is not None else "application/trig"
            media = negotiate(request.headers.get("accept", "*/*"), table, default)
            job = {
                "op": "graph",
                "graph": graph,
                "format": media,
                "generation": ep.generation(),
                "max_results": ep.cfg.max_results,
            }
            header, body = await ep.in_worker(job)
            headers = {"Vary": "Accept"}
            if request.method == "HEAD":
                headers["Content-Length"] = str(len(body))
                body = b""
            return Response(body, media_type=header["media_type"], headers=headers)
        ep.authorize(request)
        if graph is None and request.method in ("PUT", "DELETE"):
            raise HttpError(
                405, f"{request.method} needs ?graph=IRI or ?default", {"Allow": "GET, HEAD, POST"}
            )
        key = idempotency_key(request)

        # each write is one event on the change feed (robots reload their map); a replay is none
        def changed(status: int) -> dict | None:
            if status == REPLAYED:
                return None
            return {"kind": "data", "method": request.method, "graph": graph or ""}

        replayed = {"Idempotent-Replayed": "true"}
        if request.method == "DELETE":
            status = await ep.run_write(lambda: _delete(ep, graph, key), changed)  # type: ignore[arg-type]
            return Response(status_code=status, headers=replayed if status == REPLAYED else None)
        fmt = body_format(request, graph)
        raw = await ep.body(request, ep.cfg.max_data_bytes)
        if request.method == "PUT":
            status = await ep.run_write(lambda: _put(ep, graph, raw, fmt, key), changed)  # type: ignore[arg-type]
        else:
            status = await ep.run_write(lambda: _post(ep, graph, raw, fmt, key), changed)
        return Response(status_code=status, headers=replayed if status == REPLAYED else None)

    return data


def gsp_routes(ep: Endpoint, guard: Callable[[Endpoint, Callable], Callable]) -> list[BaseRoute]:
    return [Route("/data", guard(ep, data_route(ep)), methods=["GET", "HEAD", "PUT", "POST", "DELETE"])]
