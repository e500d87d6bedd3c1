"""A pool of query worker processes: where users' SPARQL text is parsed and run, so that a crash,
a runaway or an out-of-memory costs one worker and never the server.

Each worker is a process of its own, started from a fork server that has the heavy modules
imported (a replacement is ready in milliseconds), and before it reads anything it:

- caps its address space (``RLIMIT_AS``, ``memory_mb``): an allocation past it fails inside
  the worker, which answers 503 or aborts (the engine's allocator gives up with SIGABRT), and
  the abort is answered 503 too: a resource limit stopped the query, as its time limit does;
- installs the network block (:func:`bimloc.query.sandbox.block_network`) unless the endpoint
  allows ``SERVICE``; a worker that cannot install it never becomes ready, and the pool
  refuses to start;
- opens the store read-only. A read-only pyoxigraph store is a snapshot, so every job carries
  the server's store generation and a worker reopens its snapshot when it is behind.

The server sends one job at a time to an idle worker and waits for its answer off the event
loop. At the job's time limit the worker is killed (SIGKILL: the CPU is free at once) and a
new one is started; a worker that dies by itself (a parser segfault) is replaced the same way.
Messages are JSON plus raw bytes, never pickles: a worker is treated as untrusted once it has
parsed user text, and what it sends can only be a status, a message and result bytes.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import multiprocessing as mp
import os
import signal
import sys
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from typing import Any

from bimloc.core.errors import BimlocError

# Imported once by the fork server, so a replacement worker starts without importing them.
_PRELOAD = ["bimloc.query.worker_preload"]
_READY_TIMEOUT_S = 60.0


@dataclass(frozen=True, slots=True)
class PoolConfig:
    """How many workers, and what each may do. ``memory_mb`` 0 means no address-space cap."""

    workers: int = 2
    memory_mb: int = 2048
    max_depth: int = 64
    allow_service: bool = False
    allow_load: bool = False


class WorkerError(BimlocError):
    """A job got no answer: ``status`` is the HTTP status to give (503 timeout, busy or memory
    limit; 500 any other crash)."""

    def __init__(self, status: int, message: str) -> None:
        self.status = status
        super().__init__(message)


def encode(header: dict[str, Any], data: bytes = b"") -> bytes:
    """One message: a JSON header line, then the raw payload."""
    return json.dumps(header).encode() + b"\n" + data


def decode(message: bytes) -> tuple[dict[str, Any], bytes]:
    """A worker's message: its JSON header line, then the payload bytes."""
    head, _, data = message.partition(b"\n")
    header = json.loads(head)
    if not isinstance(header, dict):
        raise ValueError("worker header is not an object")
    return header, data


class _Worker:
    """One worker process and the server's end of its pipe."""

    def __init__(self, ctx: Any, location: str, cfg: PoolConfig, generation: int) -> None:
        from bimloc.query.worker_jobs import serve_jobs

        self.memory_mb = cfg.memory_mb
        self.conn, child = ctx.Pipe(duplex=True)
        args = (child, location, asdict(cfg), generation)
        self.proc = ctx.Process(target=serve_jobs, args=args, daemon=True)
        self.proc.start()
        child.close()
        if not self.conn.poll(_READY_TIMEOUT_S):
            self.kill()
            raise BimlocError("query worker did not start")
        try:
            header, _ = decode(self.conn.recv_bytes())
        except (EOFError, OSError, ValueError):
            self.kill()
            raise BimlocError(f"query worker died while starting (exit {self.proc.exitcode})") from None
        if not header.get("ready"):
            self.kill()
            from bimloc.query.sandbox import SandboxError

            raise SandboxError(str(header.get("error", "query worker failed to start")))

    def call(self, payload: bytes) -> tuple[dict[str, Any], bytes]:
        """Send a job and block until its answer; a dead worker raises :class:`WorkerError`."""
        try:
            self.conn.send_bytes(payload)
            return decode(self.conn.recv_bytes())
        except (EOFError, OSError, ValueError):
            self.proc.join(timeout=2)
            raise self._death() from None

    def _death(self) -> WorkerError:
        """Why the worker died mid-job. Under an address-space cap, SIGABRT is the allocator giving
        up (Rust's and C++'s out-of-memory path both abort), so it is the memory limit (503), not
        an engine fault; any other death (SIGSEGV from a parser's stack overflow) is a crash (500)."""
        code = self.proc.exitcode
        how = f"signal {signal.Signals(-code).name}" if code is not None and code < 0 else f"exit {code}"
        if self.memory_mb and code == -signal.SIGABRT:
            return WorkerError(
                503,
                f"query outgrew the worker memory limit of {self.memory_mb} MB ({how}) and was stopped; "
                "the worker was replaced",
            )
        return WorkerError(
            500,
            f"the query worker died running this query ({how}: a crash in the engine); it was replaced",
        )

    def signal_kill(self) -> None:
        """SIGKILL now (the CPU it used is free at once); does not wait."""
        if self.proc.pid is not None and self.proc.exitcode is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.proc.pid, signal.SIGKILL)

    def kill(self) -> None:
        self.signal_kill()
        self.proc.join(timeout=5)
        self.conn.close()


class QueryPool:
    """Worker processes over the on-disk store at ``location``; :meth:`run` is called from the
    event loop, everything that blocks happens on the pool's own threads."""

    def __init__(
        self, location: str, cfg: PoolConfig = PoolConfig(), generation: Callable[[], int] = lambda: 0
    ) -> None:
        self.location = location
        self.cfg = cfg
        self.generation = generation  # the store's write counter, read when a worker opens it
        self.ctx = mp.get_context("forkserver")
        self.ctx.set_forkserver_preload(_PRELOAD)
        self.io = ThreadPoolExecutor(max_workers=cfg.workers + 1, thread_name_prefix="bimloc-pool")
        self.idle: asyncio.Queue[_Worker] | None = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self.all: set[_Worker] = set()
        self.replaced = 0  # workers killed or dead and started again
        self.lock = threading.Lock()
        self.closed = False

    def start(self) -> None:
        """Start every worker now (blocking); raises if one cannot start (e.g. no network block)."""
        started = []
        try:
            for _ in range(self.cfg.workers):
                started.append(_Worker(self.ctx, self.location, self.cfg, self.generation()))
        except BaseException:
            for w in started:
                w.kill()
            raise
        self.all.update(started)
        self._ready = started

    def _bind_loop(self) -> asyncio.Queue[_Worker]:
        if self.idle is None:
            self.loop = asyncio.get_running_loop()
            self.idle = asyncio.Queue()
            for w in self._ready:
                self.idle.put_nowait(w)
        return self.idle

    async def run(self, job: dict[str, Any], timeout_s: float) -> tuple[dict[str, Any], bytes]:
        """Run ``job`` on an idle worker; at ``timeout_s`` (waiting included) the worker is killed
        and :class:`WorkerError` (503) raised; a worker that dies raises it (:meth:`_Worker._death`)."""
        idle = self._bind_loop()
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        try:
            w = await asyncio.wait_for(idle.get(), timeout=timeout_s)
        except asyncio.TimeoutError:
            raise WorkerError(
                503, f"all query workers stayed busy for the time limit of {timeout_s:g} s"
            ) from None
        payload = encode({**job, "timeout_s": max(deadline - loop.time(), 0.001), "limit_s": timeout_s})
        fut = loop.run_in_executor(self.io, w.call, payload)
        fut.add_done_callback(lambda f: f.cancelled() or f.exception())  # retrieved even if abandoned
        try:
            answer = await asyncio.wait_for(fut, timeout=max(deadline - loop.time(), 0.001))
        except asyncio.TimeoutError:
            self._replace(w)
            raise WorkerError(
                503, f"query exceeded its time limit of {timeout_s:g} s and was stopped"
            ) from None
        except BaseException:  # the worker died, or the client went away mid-query
            self._replace(w)
            raise
        if answer[0].get("exit"):  # the worker stops after this answer (it ran out of memory)
            self._replace(w)
        else:
            idle.put_nowait(w)
        return answer

    def _replace(self, dead: _Worker) -> None:
        """Kill ``dead`` now and start its successor on a pool thread (the loop never waits)."""
        dead.signal_kill()
        with self.lock:
            self.all.discard(dead)
            self.replaced += 1
        self.io.submit(self._respawn, dead)

    def _respawn(self, dead: _Worker) -> None:
        dead.kill()  # reap it
        while not self.closed:
            try:
                w = _Worker(self.ctx, self.location, self.cfg, self.generation())
            except BimlocError as exc:
                print(
                    f"bimloc serve: cannot start a query worker: {exc}; retrying", file=sys.stderr, flush=True
                )
                threading.Event().wait(2.0)
                continue
            with self.lock:
                if self.closed:
                    w.kill()
                    return
                assert self.loop is not None and self.idle is not None
                self.loop.call_soon_threadsafe(self.idle.put_nowait, w)
                self.all.add(w)
            return

    def pids(self) -> list[int]:
        with self.lock:
            return [w.proc.pid for w in self.all if w.proc.pid is not None]

    def close(self) -> None:
        self.closed = True
        with self.lock:
            workers = list(self.all)
            self.all.clear()
        for w in workers:
            w.kill()
        self.io.shutdown(wait=False, cancel_futures=True)
