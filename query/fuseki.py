"""A local Apache Jena Fuseki with GeoSPARQL, for the remote-backend tests and the benchmarks.

The server jar comes from Maven Central through Maven itself (``mvn dependency:get`` into
``~/.m2``); it bundles the GeoSPARQL module. The dataset is TDB2 (in memory unless asked) with a
union default graph (bimloc keeps models and maps in named graphs and queries them without
``GRAPH``), wrapped in a ``geosparql:geosparqlDataset``. Fuseki listens on 127.0.0.1 only
(``--localhost``), on a free port, and is stopped when the context exits.

On Linux the server also ends with the process that started it, however that process ends (a
signal, SIGKILL included, runs no ``__exit__``): the child asks the kernel for SIGKILL on its
parent's death (``prctl(PR_SET_PDEATHSIG)``) between fork and exec, a setting exec keeps. It is
the kernel that delivers it, so it holds where no Python code runs any more; a watchdog process
reading a pipe would be portable but is one more process that can itself be killed. SIGKILL
rather than SIGTERM: the dataset is a throwaway (in memory, or in the temporary folder ``stop``
removes), so there is nothing a clean shutdown would save. Elsewhere only ``stop`` ends it.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import httpx

from bimloc.core.errors import BimlocError

ARTIFACT = "org.apache.jena:jena-fuseki-server"
PR_SET_PDEATHSIG = 1  # <linux/prctl.h>

CONFIG = """\
PREFIX fuseki:    <http://jena.apache.org/fuseki#>
PREFIX rdf:       <http://www.w3.org/1999/02/22-rdf-syntax-ns#>
PREFIX tdb2:      <http://jena.apache.org/2016/tdb#>
PREFIX geosparql: <http://jena.apache.org/geosparql#>

[] rdf:type fuseki:Server {server_auth}.

<#service> rdf:type fuseki:Service ;
    fuseki:name "{name}" ;{service_auth}
    fuseki:endpoint [ fuseki:operation fuseki:query ; fuseki:name "query" ] ;
    fuseki:endpoint [ fuseki:operation fuseki:query ; fuseki:name "sparql" ] ;
    fuseki:endpoint [ fuseki:operation fuseki:update ; fuseki:name "update" ] ;
    fuseki:endpoint [ fuseki:operation fuseki:gsp-rw ; fuseki:name "data" ] ;
    fuseki:dataset <#geo> .

<#geo> rdf:type geosparql:geosparqlDataset ;
    geosparql:spatialIndexFile "{dir}/spatial.index" ;
    geosparql:indexEnabled true ;
    geosparql:queryRewrite true ;
    geosparql:inference true ;
    geosparql:dataset <#tdb> .

<#tdb> rdf:type tdb2:DatasetTDB2 ;
    tdb2:location "{location}" ;
    tdb2:unionDefaultGraph true .
"""


@dataclass(frozen=True, slots=True)
class FusekiConfig:
    version: str = "5.6.0"
    heap: str = "1g"
    dataset: str = "ds"
    startup_timeout_s: float = 90.0
    # TDB2 in memory ("--mem--") by default: the same engine and union default graph as on
    # disk, without the fsyncs that made a 34k-triple PUT take 9 s on a busy 2-core machine.
    on_disk: bool = False
    # HTTP Basic authentication for every request when a user is named (Jetty's password file)
    basic_user: str = ""
    basic_password: str = ""


def missing_tools() -> list[str]:
    """Which of java/mvn are not on PATH (the reason to skip where Fuseki cannot run)."""
    return [t for t in ("java", "mvn") if shutil.which(t) is None]


def fuseki_jar(version: str = "5.6.0") -> Path:
    """The server jar in the local Maven repository, fetched from Maven Central if absent."""
    rel = Path("org/apache/jena/jena-fuseki-server") / version / f"jena-fuseki-server-{version}.jar"
    jar = Path.home() / ".m2" / "repository" / rel
    if jar.is_file():
        return jar
    if missing_tools():
        raise BimlocError(f"Fuseki needs {' and '.join(missing_tools())} on PATH")
    cmd = ["mvn", "-q", "dependency:get", f"-Dartifact={ARTIFACT}:{version}"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=900, check=False)
    if done.returncode != 0 or not jar.is_file():
        tail = (done.stdout + done.stderr).strip().splitlines()[-3:]
        raise BimlocError(f"could not fetch {ARTIFACT}:{version}: {' '.join(tail)}")
    return jar


def die_with_parent() -> Callable[[], None] | None:
    """A ``preexec_fn`` that ties the child's life to this process (Linux), else None.

    The kernel sends the signal when the *thread* that forked the child ends, so start the
    server from a thread that outlives it (the main thread, as the tests and benchmarks do).
    The function runs in the forked child before exec: it only calls two system calls (libc is
    looked up here, in the parent), so it takes no lock another thread may have held at fork.
    """
    if not sys.platform.startswith("linux"):
        return None
    prctl = ctypes.CDLL(None, use_errno=True).prctl
    prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
    prctl.restype = ctypes.c_int
    parent = os.getpid()

    def child() -> None:
        if prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
        # the parent may have died between fork and prctl: then no signal would ever come
        if os.getppid() != parent:
            os._exit(1)

    return child


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Fuseki:
    """``with Fuseki() as f: RemoteStore(f.url)``: a throwaway GeoSPARQL Fuseki on loopback."""

    def __init__(self, cfg: FusekiConfig = FusekiConfig()) -> None:
        self.cfg = cfg
        self.port = 0
        self.proc: subprocess.Popen | None = None
        self.dir: Path | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/{self.cfg.dataset}"

    @property
    def auth(self) -> httpx.BasicAuth | None:
        return httpx.BasicAuth(self.cfg.basic_user, self.cfg.basic_password) if self.cfg.basic_user else None

    def start(self) -> Fuseki:
        jar = fuseki_jar(self.cfg.version)
        self.dir = Path(tempfile.mkdtemp(prefix="bimloc-fuseki-"))
        config = self.dir / "config.ttl"
        location = f"{self.dir.as_posix()}/tdb2" if self.cfg.on_disk else "--mem--"
        server_auth = service_auth = ""
        if self.cfg.basic_user:
            (self.dir / "passwd").write_text(f"{self.cfg.basic_user}: {self.cfg.basic_password}\n")
            server_auth = '; fuseki:passwd "passwd" ; fuseki:auth "basic" '
            service_auth = f'\n    fuseki:allowedUsers "{self.cfg.basic_user}" ;'
        text = CONFIG.format(
            name=self.cfg.dataset,
            dir=self.dir.as_posix(),
            location=location,
            server_auth=server_auth,
            service_auth=service_auth,
        )
        config.write_text(text, encoding="utf-8")
        self.port = free_port()
        log = (self.dir / "fuseki.log").open("wb")
        cmd = [
            "java",
            f"-Xmx{self.cfg.heap}",
            "-jar",
            str(jar),
            "--localhost",
            f"--port={self.port}",
            f"--config={config}",
        ]
        self.proc = subprocess.Popen(
            cmd, stdout=log, stderr=subprocess.STDOUT, cwd=self.dir, preexec_fn=die_with_parent()
        )
        self._wait()
        return self

    def _wait(self) -> None:
        assert self.proc is not None and self.dir is not None
        deadline = time.monotonic() + self.cfg.startup_timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                log = (self.dir / "fuseki.log").read_text(errors="replace").strip().splitlines()[-5:]
                raise BimlocError(f"Fuseki exited with {self.proc.returncode}: {' | '.join(log)}")
            try:
                r = httpx.get(f"{self.url}/query", params={"query": "ASK {}"}, timeout=2.0, auth=self.auth)
                if r.status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.25)
        self.stop()
        raise BimlocError(f"Fuseki did not answer within {self.cfg.startup_timeout_s:g} s")

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc = None
        if self.dir is not None:
            shutil.rmtree(self.dir, ignore_errors=True)
            self.dir = None

    def __enter__(self) -> Fuseki:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.stop()
