"""Benchmark helper: ``bimloc serve`` on a store directory in a subprocess, and a minimal
SPARQL 1.1 Protocol client that returns the same row dicts as the stores do."""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping
from pathlib import Path

import httpx

from bimloc.query.geosparql.compare import read_srx

BIMLOC = Path(sys.executable).with_name("bimloc")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class HttpStore:
    """A GraphStore-shaped client over HTTP (SELECT/ASK only); bindings as one VALUES row."""

    def __init__(self, url: str) -> None:
        self.location = url
        self.client = httpx.Client(timeout=60.0)

    def query(self, sparql: str, bindings: Mapping[str, object] | None = None):
        from bimloc.query.sparqltext import bind_values

        r = self.client.post(
            self.location,
            data={"query": bind_values(sparql, bindings)},  # type: ignore[arg-type]
            headers={"Accept": "application/sparql-results+xml"},
        )
        if r.status_code != 200:
            raise ValueError(f"HTTP {r.status_code}: {r.text[:200]}")
        with tempfile.NamedTemporaryFile(suffix=".srx") as f:
            f.write(r.content)
            f.flush()
            _, sols = read_srx(f.name)
        return sols

    # the compliance runner calls the typed GraphStore methods; the answer's form decides here
    select = ask = query

    def close(self) -> None:
        self.client.close()


@contextlib.contextmanager
def serve(store_dir: Path, timeout_s: float = 30.0) -> Iterator[HttpStore]:
    """``bimloc serve --store store_dir`` on a free port until the block ends."""
    port = free_port()
    proc = subprocess.Popen(
        [
            str(BIMLOC),
            "serve",
            "--store",
            str(store_dir),
            "--port",
            str(port),
            "--max-results",
            "1000000",
            "--timeout",
            "600",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env={**os.environ, "BIMLOC_UPDATE_TOKEN": ""},
    )
    url = f"http://127.0.0.1:{port}/sparql"
    client = HttpStore(url)
    try:
        t0 = time.monotonic()
        while True:
            try:
                client.query("ASK {}")
                break
            except (httpx.HTTPError, ValueError):
                if proc.poll() is not None or time.monotonic() - t0 > timeout_s:
                    err = proc.stderr.read().decode() if proc.stderr else ""
                    raise RuntimeError(f"bimloc serve did not start: {err[-400:]}") from None
                time.sleep(0.2)
        yield client
    finally:
        client.close()
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()


def store_dir_from(load, root: Path, name: str) -> Path:
    """A closed on-disk store under ``root`` filled by ``load(embedded_store)``."""
    from bimloc.query.store import EmbeddedStore

    d = root / name
    s = EmbeddedStore(d)
    load(s)
    s.close()
    return d
