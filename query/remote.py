"""A :class:`GraphStore` over HTTP: SPARQL 1.1 Protocol for queries and updates, the Graph Store
HTTP Protocol for bulk data. Works with Apache Jena Fuseki, ``bimloc serve`` and other endpoints.

Results come back as pyoxigraph terms (pyoxigraph parses the SPARQL results), so layers above
cannot tell the backends apart. The protocol has no bindings, so each bound term goes into the
text as a one-row ``VALUES`` at the start of the WHERE group, written by pyoxigraph as an escaped
N-Triples token (``sparqltext.bind_values``): a value can never become query syntax.

URLs: a Fuseki dataset ``http://host:3030/ds`` means ``/ds/query``, ``/ds/update`` and ``/ds/data``;
a URL ending in ``/sparql`` (``bimloc serve``) is the query and update endpoint, with the Graph
Store beside it at ``/data``. Servers laid out otherwise (GraphDB's ``/repositories/R`` and
``/statements``, Oxigraph server's ``/query``, ``/update``, ``/store``) are given their URLs
explicitly in the ``[remote]`` table of ``bimloc.toml`` (:class:`RemoteConfig`), which also
chooses Bearer (a token with writes) or Basic authentication (with every request).
"""

from __future__ import annotations

import dataclasses
import gzip
import os
import time
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import httpx
import pyoxigraph as ox

from bimloc import ontology
from bimloc.core import config
from bimloc.core.errors import BimlocError
from bimloc.query import batch
from bimloc.query.changes import bump_update
from bimloc.query.commit import lines, update_text
from bimloc.query.sparqltext import bind_values, query_form
from bimloc.query.store import Bindings, Dataset, Row, Stream, Term, rows, wrong_form

JSON_RESULTS = "application/sparql-results+json"
TSV_RESULTS = "text/tab-separated-values"
N_TRIPLES = "application/n-triples"
N_QUADS = "application/n-quads"


class _RetryError(Exception):
    """A batch attempt whose outcome is unknown (timeout, lost connection, 5xx gateway)."""


@dataclass(frozen=True, slots=True)
class RemoteConfig:
    """How a remote store is reached (``[remote]`` in ``bimloc.toml``). Credentials never go in
    the file: the Bearer token is ``BIMLOC_UPDATE_TOKEN``, the Basic password
    ``BIMLOC_HTTP_PASSWORD``."""

    query_url: str = ""  # SPARQL query endpoint; "" = derived from the store URL
    update_url: str = ""  # SPARQL update endpoint; "" = derived
    graph_store_url: str = ""  # Graph Store Protocol endpoint; "" = derived, "none" = the server has none
    auth: Literal["bearer", "basic", "none"] = "bearer"  # bearer: token with writes; basic: every request
    username: str = ""  # for Basic authentication

    @classmethod
    def from_toml(cls, path: str | Path | None = None) -> RemoteConfig:
        return config.load(cls, "remote", path)


@dataclass(frozen=True, slots=True)
class Endpoints:
    query: str
    update: str
    data: str | None  # Graph Store Protocol; None if the server has none
    batch: str | None = None  # bimloc serve's idempotent batch route (/api/batch)
    changes: str | None = None  # bimloc serve's change feed (/api/changes, Server-Sent Events)
    storey_map: str | None = None  # bimloc serve's whole-storey map (/api/map)

    @classmethod
    def derive(cls, url: str) -> Endpoints:
        base = url.rstrip("/")
        head, _, last = base.rpartition("/")
        if last == "sparql":  # bimloc serve's layout (other /sparql servers answer 404 on /api)
            api = f"{head}/api"
            return cls(base, base, f"{head}/data", f"{api}/batch", f"{api}/changes", f"{api}/map")
        if last in ("query", "update", "data", "get"):
            return cls(f"{head}/query", f"{head}/update", f"{head}/data")
        return cls(f"{base}/query", f"{base}/update", f"{base}/data")

    @classmethod
    def of(cls, url: str, cfg: RemoteConfig) -> Endpoints:
        """The configured URLs, each one not given derived from ``url``."""
        d = cls.derive(url)
        data = {"": d.data, "none": None}.get(cfg.graph_store_url, cfg.graph_store_url)
        return cls(
            cfg.query_url or d.query, cfg.update_url or d.update, data, d.batch, d.changes, d.storey_map
        )


def _as_nt(data: bytes, fmt: ox.RdfFormat) -> str:
    """A graph's triples as N-Triples in pyoxigraph's spelling (every line is valid inside
    ``INSERT DATA``, blank nodes included)."""
    try:
        triples = ox.parse(data, format=fmt)
        return (ox.serialize(triples, format=ox.RdfFormat.N_TRIPLES) or b"").decode("utf-8")
    except SyntaxError as exc:
        raise BimlocError(f"not valid {fmt.name}: {exc}") from None


def replace_text(graphs: Mapping[str, bytes], fmt: ox.RdfFormat = ox.RdfFormat.N_TRIPLES) -> list[str]:
    """The update operations that make each graph hold exactly its new triples."""
    ops = []
    for g, data in graphs.items():
        ops.append(f"DROP SILENT GRAPH {ox.NamedNode(g)}")
        nt = _as_nt(data, fmt)
        if nt:
            ops.append(f"INSERT DATA {{ GRAPH {ox.NamedNode(g)} {{\n{nt}}} }}")
    return ops


class RemoteStore:
    """A remote SPARQL 1.1 dataset. ``timeout_s`` bounds every HTTP exchange (default 60 s,
    or ``BIMLOC_HTTP_TIMEOUT``). With ``cfg.auth`` "bearer", ``update_token`` (default
    ``BIMLOC_UPDATE_TOKEN``) is sent as a Bearer token with writes; with "basic",
    ``cfg.username`` and ``password`` (default ``BIMLOC_HTTP_PASSWORD``) go with every request
    (Fuseki and GraphDB protect reads too)."""

    def __init__(
        self,
        url: str,
        endpoints: Endpoints | None = None,
        timeout_s: float | None = None,
        headers: Mapping[str, str] | None = None,
        update_token: str | None = None,
        cfg: RemoteConfig = RemoteConfig(),
        password: str | None = None,
        retries: int = 3,
    ) -> None:
        self.location = url
        self.retries = retries
        self.retried = 0  # batch attempts sent again after a timeout (for benchmarks, logs)
        self.read_only = False  # the endpoint decides (an update without its token gets 401/403)
        self.endpoints = endpoints or Endpoints.of(url, cfg)
        if timeout_s is None:  # slow endpoints (or busy machines): BIMLOC_HTTP_TIMEOUT seconds
            timeout_s = float(os.environ.get("BIMLOC_HTTP_TIMEOUT") or 60.0)
        auth = None
        if cfg.auth == "basic":
            secret = os.environ.get("BIMLOC_HTTP_PASSWORD", "") if password is None else password
            auth = httpx.BasicAuth(cfg.username, secret)
        self.client = httpx.Client(timeout=timeout_s, headers=dict(headers or {}), auth=auth)
        # Writes to a token-protected endpoint (another `bimloc serve`): the token goes with
        # updates and Graph Store writes only, never with queries.
        token = os.environ.get("BIMLOC_UPDATE_TOKEN") if update_token is None else update_token
        bearer = cfg.auth == "bearer" and token
        self.write_headers = {"Authorization": f"Bearer {token}"} if bearer else {}

    # -- HTTP -------------------------------------------------------------------------------
    def _send(self, method: str, url: str, timeout_s: float | None = None, **kw) -> httpx.Response:
        try:
            r = self.client.request(method, url, timeout=timeout_s or httpx.USE_CLIENT_DEFAULT, **kw)
        except httpx.TimeoutException:
            raise BimlocError(f"no answer within {timeout_s or self.client.timeout.read} s", url) from None
        except httpx.HTTPError as exc:
            raise BimlocError(f"cannot reach the endpoint: {exc}", url) from None
        return self._check(r, url)

    @staticmethod
    def _check(r: httpx.Response, url: str) -> httpx.Response:
        if r.status_code >= 400:
            text = r.text.strip().splitlines()
            detail = " ".join(text[:3])[:400] if text else r.reason_phrase
            raise BimlocError(f"HTTP {r.status_code}: {detail}", url)
        return r

    def _post_query(
        self, sparql: str, accept: str, timeout_s: float | None = None, dataset: Dataset | None = None
    ) -> bytes:
        form: dict[str, str | list[str]] = {"query": sparql}
        if dataset:
            form["default-graph-uri"] = list(dataset.default or ())
            form["named-graph-uri"] = list(dataset.named or ())
        r = self._send("POST", self.endpoints.query, timeout_s, data=form, headers={"Accept": accept})
        return r.content

    # -- GraphStore -------------------------------------------------------------------------
    @property
    def generation(self) -> None:
        return None  # others write the endpoint too: callers ask the data for a version

    @property
    def map_generation(self) -> None:
        return None

    @property
    def index_generation(self) -> None:
        return None

    def _form(self, sparql: str, bindings: Bindings, *expected: str) -> str:
        text = bind_values(sparql, bindings)
        if query_form(text) not in expected:
            raise wrong_form(" or ".join(expected), text)
        return text

    def select(self, sparql: str, bindings: Bindings = None) -> list[Row]:
        text = self._form(sparql, bindings, "SELECT")
        parsed = ox.parse_query_results(self._post_query(text, JSON_RESULTS), ox.QueryResultsFormat.JSON)
        if not isinstance(parsed, ox.QuerySolutions):
            raise wrong_form("SELECT", text)
        return rows(parsed)

    def ask(self, sparql: str, bindings: Bindings = None) -> bool:
        text = self._form(sparql, bindings, "ASK")
        parsed = ox.parse_query_results(self._post_query(text, JSON_RESULTS), ox.QueryResultsFormat.JSON)
        if not isinstance(parsed, ox.QueryBoolean):
            raise wrong_form("ASK", text)
        return bool(parsed)

    def construct(self, sparql: str, bindings: Bindings = None) -> list[ox.Triple]:
        text = self._form(sparql, bindings, "CONSTRUCT", "DESCRIBE")
        return [q.triple for q in ox.parse(self._post_query(text, N_TRIPLES), ox.RdfFormat.N_TRIPLES)]

    def stream(
        self,
        sparql: str,
        bindings: Bindings = None,
        timeout_s: float | None = None,
        dataset: Dataset | None = None,
    ) -> Stream:
        text = bind_values(sparql, bindings)
        form = query_form(text)
        if form in ("CONSTRUCT", "DESCRIBE"):
            kind, accept = "graph", N_TRIPLES
        elif form == "ASK":
            kind, accept = "boolean", JSON_RESULTS
        else:
            kind, accept = "solutions", TSV_RESULTS
        data = self._post_query(text, accept, timeout_s, dataset)
        return Stream(kind, lambda out: out.write(data))

    def quads(
        self,
        subject: Term | None = None,
        predicate: ox.NamedNode | None = None,
        obj: Term | None = None,
        graph: ox.NamedNode | None = None,
    ) -> Iterator[ox.Quad]:
        given = {"s": subject, "p": predicate, "o": obj, "g": graph}
        found = self.select(
            "SELECT ?s ?p ?o ?g WHERE { GRAPH ?g { ?s ?p ?o } }",
            {k: v for k, v in given.items() if v is not None},
        )
        for r in found:
            yield ox.Quad(
                given["s"] or r["s"], given["p"] or r["p"], given["o"] or r["o"], given["g"] or r["g"]
            )  # type: ignore[arg-type]

    def update(self, sparql: str, bindings: Mapping[str, Term] | None = None) -> None:
        """One request (the protocol's "update via POST directly", which has no form-size cap),
        so one transaction on Fuseki: all its operations are applied or none."""
        text = bind_values(sparql, bindings)
        self._send(
            "POST",
            self.endpoints.update,
            content=text.encode("utf-8"),
            headers={"Content-Type": "application/sparql-update; charset=utf-8", **self.write_headers},
        )

    def switch_update(self, sparql: str, bindings: Mapping[str, Term] | None = None) -> None:
        """As :meth:`update` (a remote store keeps no spatial index of its own)."""
        self.update(sparql, bindings)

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
        # ONE update request carrying all the data (not staging graphs: on a dataset with a
        # union default graph, staged triples would be visible beside the live ones); the
        # change log moves with it, so robots polling the endpoint reload their map.
        self.update(" ;\n".join([*replace_text(graphs, fmt), bump_update()]))

    def commit(self, subject: str, graphs: Mapping[str, bytes], entry: bytes) -> str:
        # The endpoint has no recovery hook, so the graphs and the catalog entry go in ONE
        # update request: Fuseki applies it in one transaction, and a failure anywhere in it
        # leaves the old model and entry as they were. DELETE WHERE takes no VALUES block: the
        # subject goes in as pyoxigraph writes the IRI.
        ops = replace_text(graphs)
        ops.append(f"DELETE WHERE {{ GRAPH <{ontology.CATALOG_GRAPH}> {{ {ox.NamedNode(subject)} ?p ?o }} }}")
        ops.append(update_text({}, {ontology.CATALOG_GRAPH: lines(entry)}))
        ops.append(bump_update())  # robots polling the endpoint reload their map
        self.update(" ;\n".join(op for op in ops if op))
        return "remote"

    def add_quads(self, quads: Iterable[ox.Quad], batch_id: str | None = None) -> bool:
        """One atomic, idempotent request (:mod:`bimloc.query.batch`): ``bimloc serve``'s batch
        route, else one conditional SPARQL update. A timeout or a lost connection is retried
        with the same id (``retries`` times), so the batch is stored once whatever happened to
        the answer. Returns False when the attempt answered found the batch already there (a
        lost answer's attempt included): ``bimloc serve`` says so; elsewhere the batch record
        names the attempt that applied it, and is asked."""
        quads = list(quads)
        batch_id = batch_id or batch.new_id()
        batch.batch_node(batch_id)  # refuse a bad id before sending anything
        for attempt in range(self.retries + 1):
            try:
                return self._send_batch(quads, batch_id, batch.new_id())
            except _RetryError:
                if attempt == self.retries:
                    raise BimlocError(
                        f"batch {batch_id} not acknowledged after {self.retries + 1} attempts", self.location
                    ) from None
                self.retried += 1
                time.sleep(min(0.2 * 2**attempt, 2.0))
        raise AssertionError("unreachable")

    def _send_batch(self, quads: list[ox.Quad], batch_id: str, attempt: str) -> bool:
        try:
            if self.endpoints.batch is not None:
                body = gzip.compress(ox.serialize(quads, format=ox.RdfFormat.N_QUADS) or b"", 1)
                r = self.client.post(
                    self.endpoints.batch,
                    params={"id": batch_id},
                    content=body,
                    headers={"Content-Type": N_QUADS, "Content-Encoding": "gzip", **self.write_headers},
                )
                if r.status_code in (404, 405):  # a /sparql endpoint that is not bimloc serve
                    self.endpoints = dataclasses.replace(
                        self.endpoints, batch=None, changes=None, storey_map=None
                    )
                    return self._send_batch(quads, batch_id, attempt)
                if r.status_code in (502, 503, 504):
                    raise _RetryError
                self._check(r, self.endpoints.batch)
                return bool(r.json().get("applied", True))
            r = self.client.post(
                self.endpoints.update,
                content=batch.conditional_update(quads, batch_id, attempt).encode("utf-8"),
                headers={"Content-Type": "application/sparql-update; charset=utf-8", **self.write_headers},
            )
            if r.status_code in (502, 503, 504):
                raise _RetryError
            self._check(r, self.endpoints.update)
            # SPARQL Update answers a skipped insert as it answers an applied one: ask whether
            # the record is this attempt's
            return self.ask(batch.applied_by(batch_id, attempt))
        except (httpx.TimeoutException, httpx.TransportError):
            raise _RetryError from None

    def close(self) -> None:
        self.client.close()
