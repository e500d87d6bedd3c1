"""The endpoint's routes for a fleet of robots on one graph.

- ``GET /api/map?storey=IRI``: the storey's whole map (every feature, its WKT and whether
  it is perceivable) from the server's index, with the generation and epoch it was read at,
  so a robot reads it once and resumes the feed from there. In-process, like ``/api/near``.
- ``GET /api/changes``: the change feed (:mod:`bimloc.query.changes`) as Server-Sent Events;
  ``?since=GENERATION`` or ``Last-Event-ID`` resumes. Public like the map routes (it says
  which features changed, not more than ``/api/features`` does); bounded in number.
- ``POST /api/batch?id=ID``: an association batch (N-Quads, ``Content-Encoding: gzip``
  allowed) added in one transaction with its id recorded (:mod:`bimloc.query.batch`), so a
  retried batch is stored once. Batches that leave the map alone are committed together with
  the others waiting (:func:`batch_writer`), one disk sync for all of them. Token holders
  only. The body is capped before (``1 MB``) and after decompression (``max_batch_bytes``); a
  small one (a robot's second of associations) is parsed on the event loop, a larger one on
  a thread. An N-Quads document holds no SPARQL, so no worker has to look at it.
"""

from __future__ import annotations

import asyncio
import json
import zlib
from typing import TYPE_CHECKING, Any

import pyoxigraph as ox
from starlette.requests import Request
from starlette.responses import JSONResponse, Response, StreamingResponse
from starlette.routing import BaseRoute, Route

from bimloc.query import batch
from bimloc.query.writes import BULK, Grouped

if TYPE_CHECKING:
    from bimloc.query.server import Endpoint


def decompress(body: bytes, encoding: str, limit: int) -> bytes:
    """The body as sent before ``Content-Encoding`` (identity or gzip), at most ``limit`` bytes."""
    from bimloc.query.server import HttpError

    encoding = encoding.strip().lower()
    if encoding in ("", "identity"):
        data = body
    elif encoding == "gzip":
        d = zlib.decompressobj(16 + zlib.MAX_WBITS)
        try:
            data = d.decompress(body, limit + 1)
        except zlib.error as exc:
            raise HttpError(400, f"body is not valid gzip: {exc}") from None
        if not d.eof and len(data) <= limit:
            raise HttpError(400, "body is truncated gzip")
    else:
        raise HttpError(415, f"unsupported Content-Encoding {encoding!r} (gzip or identity)")
    if len(data) > limit:
        raise HttpError(413, f"batch over the limit of {limit} bytes once decompressed")
    return data


def parse_quads(data: bytes) -> list[ox.Quad]:
    from bimloc.query.server import HttpError

    try:
        return list(ox.parse(data, format=ox.RdfFormat.N_QUADS))
    except SyntaxError as exc:
        raise HttpError(400, f"body is not valid N-Quads: {exc}") from None


_INLINE_BODY = 16_000  # a batch body this small (a robot's second) is parsed on the event loop
_INLINE_DATA = 256_000  # ... if it decompresses to at most this (else on a thread)


def small_batch(body: bytes, encoding: str, limit: int) -> list[ox.Quad] | None:
    """A small batch's quads, parsed here (a fraction of a millisecond: cheaper than a hop to
    a thread and back), or None for a body too large for that."""
    from bimloc.query.server import HttpError

    if len(body) > _INLINE_BODY:
        return None
    try:
        return parse_quads(decompress(body, encoding, min(limit, _INLINE_DATA)))
    except HttpError as exc:
        if exc.status == 413 and limit > _INLINE_DATA:
            return None
        raise


def batch_writer(ep: Endpoint) -> Grouped:
    """The endpoint's writer of association batches that leave the map alone: those waiting
    are committed together, in one transaction, each with its batch record (or skipped, when
    its id is already recorded: :meth:`~bimloc.query.store.OwnedStore.add_batches`), so each
    batch is still whole or absent and stored once."""

    def commit(items: list[tuple[list[ox.Quad], str]]) -> list[bool]:
        with ep.write_lock:
            return ep.store.add_batches(items)

    return Grouped(ep.writes, commit)


def fleet_routes(ep: Endpoint) -> list[BaseRoute]:
    from bimloc.query.server import HttpError, _guard

    async def changes(request: Request) -> Response:
        log = ep.changes
        if log.clients >= ep.feed.max_clients:
            raise HttpError(
                503, f"{ep.feed.max_clients} change feeds are open; try again later", {"Retry-After": "5"}
            )
        since = request.query_params.get("since")
        if since is not None and not since.isdigit():
            raise HttpError(400, "since must be a generation (a non-negative integer)")
        start = log.resume_point(since, request.headers.get("last-event-id"))

        async def stream() -> Any:
            log.clients += 1
            try:
                async for chunk in log.follow(start, ep.feed):
                    yield chunk
            finally:
                log.clients -= 1

        return StreamingResponse(
            stream(),
            media_type="text/event-stream",
            headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
        )

    async def add_batch(request: Request) -> Response:
        ep.authorize(request)
        batch_id = request.query_params.get("id", "")
        batch.batch_node(batch_id)  # a bad id is a BimlocError: 400
        ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
        if ctype not in ("application/n-quads", "text/x-nquads"):
            raise HttpError(415, f"a batch is application/n-quads, not {ctype!r}")
        body = await ep.body(request)
        encoding = request.headers.get("content-encoding", "")
        quads = small_batch(body, encoding, ep.cfg.max_batch_bytes)
        if quads is None:
            quads = await asyncio.get_running_loop().run_in_executor(
                None, lambda: parse_quads(decompress(body, encoding, ep.cfg.max_batch_bytes))
            )
        graphs = batch.map_graphs(quads)

        def described(done: bool) -> dict[str, Any] | None:
            return {"kind": "batch", "batch": batch_id, "graphs": graphs} if done and graphs else None

        if graphs:  # a map change: alone, published on the feed
            done = await ep.run_write(lambda: ep.store.add_quads(quads, batch_id), described, BULK)
        else:
            done = await asyncio.wrap_future(ep.batches.submit((quads, batch_id)))
        return JSONResponse(
            {"batch": batch_id, "applied": done, "quads": len(quads), "generation": ep.generation()}
        )

    maps: dict[tuple[str, str], tuple[int, bytes]] = {}  # (storey, sensor) -> (map generation, features)

    async def storey_map(request: Request) -> Response:
        from bimloc.query import map as query_map
        from bimloc.query.features import to_json

        storey = request.query_params.get("storey")
        if not storey:
            raise HttpError(400, "missing parameter storey")
        sensor = request.query_params.get("sensor", "lidar2d")
        # Both generations are read between writes (a write counts itself in one, then the
        # other) and before the map is read: a feed resumed from the generation replays every
        # change the read may have missed (applying a switch twice changes nothing). The
        # features are kept per storey, sensor and map generation (association batches leave
        # it), so a fleet starting at once, or while writing its runs, costs one read; a kept
        # answer is as current as the generation read now, since the map did not move since.
        def positions(_limits: Any) -> tuple[int, int | None]:
            with ep.write_lock:
                return ep.generation(), ep.store.map_generation

        generation, map_generation = await ep.run_local(positions)
        key = (storey, sensor)
        hit = maps.get(key)
        if hit is None or hit[0] != map_generation:
            feats = await ep.run_local(lambda _l: query_map.storey_features(ep.store, storey, sensor))
            maps[key] = hit = (map_generation, json.dumps([to_json(f) for f in feats]).encode())
        head = json.dumps({"epoch": ep.changes.epoch, "generation": generation})[:-1].encode()
        return Response(head + b', "features": ' + hit[1] + b"}", media_type="application/json")

    return [
        Route("/api/map", _guard(ep, storey_map), methods=["GET"]),
        Route("/api/changes", _guard(ep, changes), methods=["GET"]),
        Route("/api/batch", _guard(ep, add_batch), methods=["POST"]),
    ]
