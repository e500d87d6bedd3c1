"""A :class:`GraphStore` over HTTP: SPARQL 1.1 Protocol for queries and updates, the Graph Store
HTTP Protocol for bulk data. Works with Apache Jena Fuseki, ``bimloc serve`` and other endpoints.

Results come back as pyoxigraph terms (pyoxigraph parses the SPARQL results), so layers above
cannot tell the backends apart. The protocol has no bindings, so each bound term goes into the
text as a one-row ``VALUES`` at the start of the WHERE group, written by pyoxigraph as an escaped
N-Triples token (``sparqltext.bind_values``): a value can never become query syntax.

URLs: a Fuseki dataset ``http://host:3030/ds`` means ``/ds/query``, ``/ds/update`` and ``/ds/data``;
a URL ending in ``/sparql``, ``/query`` or ``/update`` is taken as the endpoint itself.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import httpx
import pyoxigraph as ox

from bimloc.errors import BimlocError
from bimloc.query.sparqltext import bind_values, query_form
from bimloc.query.store import STAGING, Result, Term, rows

JSON_RESULTS = "application/sparql-results+json"
TSV_RESULTS = "text/tab-separated-values"
N_TRIPLES = "application/n-triples"


@dataclass(frozen=True, slots=True)
class Endpoints:
    query: str
    update: str
    data: str | None  # Graph Store Protocol; None if the server has none

    @classmethod
    def derive(cls, url: str) -> Endpoints:
        base = url.rstrip("/")
        head, _, last = base.rpartition("/")
        if last == "sparql":
            return cls(base, base, None)
        if last in ("query", "update", "data", "get"):
            return cls(f"{head}/query", f"{head}/update", f"{head}/data")
        return cls(f"{base}/query", f"{base}/update", f"{base}/data")


class RemoteStore:
    """A remote SPARQL 1.1 dataset. ``timeout_s`` bounds every HTTP exchange (default 60 s,
    or ``BIMLOC_HTTP_TIMEOUT``); ``update_token`` (default ``BIMLOC_UPDATE_TOKEN``) is sent as a
    Bearer token with writes."""

    def __init__(
        self,
        url: str,
        endpoints: Endpoints | None = None,
        timeout_s: float | None = None,
        headers: Mapping[str, str] | None = None,
        update_token: str | None = None,
    ) -> None:
        self.location = url
        self.endpoints = endpoints or Endpoints.derive(url)
        if timeout_s is None:  # slow endpoints (or busy machines): BIMLOC_HTTP_TIMEOUT seconds
            timeout_s = float(os.environ.get("BIMLOC_HTTP_TIMEOUT") or 60.0)
        self.client = httpx.Client(timeout=timeout_s, headers=dict(headers or {}))
        # Writes to a token-protected endpoint (another `bimloc serve`): the token goes with
        # updates and Graph Store writes only, never with queries.
        token = os.environ.get("BIMLOC_UPDATE_TOKEN") if update_token is None else update_token
        self.write_headers = {"Authorization": f"Bearer {token}"} if token else {}

    # -- HTTP -------------------------------------------------------------------------------
    def _send(self, method: str, url: str, timeout_s: float | None = None, **kw) -> httpx.Response:
        try:
            r = self.client.request(method, url, timeout=timeout_s or httpx.USE_CLIENT_DEFAULT, **kw)
        except httpx.TimeoutException:
            raise BimlocError(f"no answer within {timeout_s or self.client.timeout.read} s", url) from None
        except httpx.HTTPError as exc:
            raise BimlocError(f"cannot reach the endpoint: {exc}", url) from None
        if r.status_code >= 400:
            text = r.text.strip().splitlines()
            detail = " ".join(text[:3])[:400] if text else r.reason_phrase
            raise BimlocError(f"HTTP {r.status_code}: {detail}", url)
        return r

    def _post_query(self, sparql: str, accept: str, timeout_s: float | None = None) -> bytes:
        r = self._send(
            "POST", self.endpoints.query, timeout_s, data={"query": sparql}, headers={"Accept": accept}
        )
        return r.content

    # -- GraphStore -------------------------------------------------------------------------
    def query(self, sparql: str, bindings: Mapping[str, Term] | None = None) -> Result:
        text = bind_values(sparql, bindings)
        if query_form(text) in ("CONSTRUCT", "DESCRIBE"):
            return list(ox.parse(self._post_query(text, N_TRIPLES), ox.RdfFormat.N_TRIPLES))
        parsed = ox.parse_query_results(self._post_query(text, JSON_RESULTS), ox.QueryResultsFormat.JSON)
        if isinstance(parsed, ox.QueryBoolean):
            return bool(parsed)
        return rows(parsed)

    def query_bytes(
        self, sparql: str, bindings: Mapping[str, Term] | None = None, timeout_s: float | None = None
    ) -> tuple[str, bytes]:
        """("solutions", TSV) | ("boolean", JSON) | ("graph", N-Triples), for ``results``."""
        text = bind_values(sparql, bindings)
        form = query_form(text)
        if form in ("CONSTRUCT", "DESCRIBE"):
            return "graph", self._post_query(text, N_TRIPLES, timeout_s)
        if form == "ASK":
            return "boolean", self._post_query(text, JSON_RESULTS, timeout_s)
        return "solutions", self._post_query(text, TSV_RESULTS, timeout_s)

    def update(self, sparql: str, bindings: Mapping[str, Term] | None = None) -> None:
        text = bind_values(sparql, bindings)
        self._send("POST", self.endpoints.update, data={"update": text}, headers=self.write_headers)

    def _gsp(self, method: str, data: bytes, fmt: ox.RdfFormat, graph: str | None) -> None:
        if self.endpoints.data is None:
            raise BimlocError("this endpoint has no Graph Store Protocol URL for bulk data", self.location)
        params = {"graph": graph} if graph else ({} if fmt.supports_datasets else {"default": ""})
        self._send(
            method,
            self.endpoints.data,
            params=params,
            content=data,
            headers={"Content-Type": fmt.media_type, **self.write_headers},
        )

    def load(self, data: bytes, fmt: ox.RdfFormat, graph: str | None = None) -> None:
        """POST a file's triples/quads (one request, one transaction on Fuseki)."""
        self._gsp("POST", data, fmt, graph)

    def replace_graphs(self, graphs: Mapping[str, bytes], fmt: ox.RdfFormat = ox.RdfFormat.N_TRIPLES) -> None:
        # As in the embedded store: PUT each graph under a staging name, then swap all of them
        # in with ONE update request, so readers see the old graphs or the new ones, never a mix.
        staged = {}
        for g, data in graphs.items():
            s = f"{STAGING}{uuid.uuid4().hex}"
            self._gsp("PUT", data, fmt, s)
            staged[g] = s
        ops = [f"DROP SILENT GRAPH <{g}> ; MOVE SILENT GRAPH <{s}> TO GRAPH <{g}>" for g, s in staged.items()]
        self.update(" ;\n".join(ops))

    def add_quads(self, quads: Iterable[ox.Quad]) -> None:
        quads = list(quads)
        if self.endpoints.data is None:  # e.g. `bimloc serve`: SPARQL only, so INSERT DATA
            self._insert_data(quads)
            return
        data = ox.serialize(quads, format=ox.RdfFormat.N_QUADS)
        if data:
            self._gsp("POST", data, ox.RdfFormat.N_QUADS, None)

    def _insert_data(self, quads: list[ox.Quad], max_bytes: int = 256_000) -> None:
        """INSERT DATA requests of at most ``max_bytes`` (endpoints cap request bodies), each
        its own transaction: callers that need all-or-nothing mark completion last (runs do)."""
        parts: list[str] = []
        size = 0
        for q in quads:
            graph = "" if isinstance(q.graph_name, ox.DefaultGraph) else str(q.graph_name)
            line = f"GRAPH {graph} {{ {q.triple} . }}" if graph else f"{q.triple} ."
            if parts and size + len(line) > max_bytes:
                self.update("INSERT DATA { " + "\n".join(parts) + " }")
                parts, size = [], 0
            parts.append(line)
            size += len(line) + 1
        if parts:
            self.update("INSERT DATA { " + "\n".join(parts) + " }")

    def close(self) -> None:
        self.client.close()
