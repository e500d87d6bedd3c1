"""What every HTTP request to ``bimloc serve`` passes before a route sees it, and the uvicorn setup.

- :class:`SecurityHeaders`: ``X-Content-Type-Options: nosniff``, the page's CSP and
  ``Referrer-Policy`` on every response (static files and error answers included), so no
  route can forget them.
- :class:`SameOrigin`: a request that carries a foreign ``Origin`` (another site's form or
  fetch) is refused unless that origin is listed for CORS. Browsers send ``Origin`` on every
  cross-site POST, so a page elsewhere cannot make a visitor's browser query the endpoint.
- :func:`header_timeout_protocol`: uvicorn's h11 protocol with a deadline for the request line
  and headers (uvicorn has none: a client could hold a connection open forever); h11 already
  caps their size.
- :func:`bind` and :func:`run`: the listening socket is bound first, so that ``serve`` can
  install the network block in its own process (updates and the map routes run there) before
  it starts anything else; accepting connections on a socket bound before the block needs no
  new socket.
"""

from __future__ import annotations

import asyncio
import socket
from typing import Any

from starlette.datastructures import Headers, MutableHeaders
from starlette.responses import PlainTextResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from bimloc.query.webapp import CSP

SECURITY_HEADERS = {
    "X-Content-Type-Options": "nosniff",
    "Content-Security-Policy": CSP,
    "Referrer-Policy": "no-referrer",
}


class SecurityHeaders:
    """Adds :data:`SECURITY_HEADERS` to every HTTP response that does not set them itself."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = MutableHeaders(scope=message)
                for k, v in SECURITY_HEADERS.items():
                    headers.setdefault(k, v)
            await send(message)

        await self.app(scope, receive, send_with_headers)


class SameOrigin:
    """Refuses (403) requests whose ``Origin`` is neither this server nor a listed CORS origin."""

    def __init__(self, app: ASGIApp, allowed: tuple[str, ...] = ()) -> None:
        self.app = app
        self.allowed = set(allowed)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            headers = Headers(scope=scope)
            origin = headers.get("origin")
            own = f"{scope.get('scheme', 'http')}://{headers.get('host', '')}"
            if origin is not None and origin != own and origin not in self.allowed:
                refuse = PlainTextResponse(
                    "cross-origin requests are refused (start the server with --cors ORIGIN to allow one)\n",
                    status_code=403,
                )
                await refuse(scope, receive, send)
                return
        await self.app(scope, receive, send)


def header_timeout_protocol(timeout_s: float) -> type:
    """uvicorn's h11 protocol, closing a connection whose request line and headers are not
    complete within ``timeout_s`` of its opening or of the previous response."""
    from uvicorn.protocols.http.h11_impl import H11Protocol

    class HeaderTimeoutProtocol(H11Protocol):
        def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
            super().connection_made(transport)
            self._arm()

        def _arm(self) -> None:
            self._waiting_since = self.cycle  # a new cycle appears when headers are complete
            self._header_timer: asyncio.TimerHandle | None = self.loop.call_later(timeout_s, self._expired)

        def _disarm(self) -> None:
            if self._header_timer is not None:
                self._header_timer.cancel()
                self._header_timer = None

        def data_received(self, data: bytes) -> None:
            super().data_received(data)
            if self._header_timer is not None and self.cycle is not self._waiting_since:
                self._disarm()

        def on_response_complete(self) -> None:
            super().on_response_complete()
            idle = self.cycle is None or self.cycle.response_complete
            if self._header_timer is None and idle and not self.transport.is_closing():
                self._arm()

        def connection_lost(self, exc: Exception | None) -> None:
            self._disarm()
            super().connection_lost(exc)

        def _expired(self) -> None:
            self._header_timer = None
            if self.cycle is self._waiting_since and not self.transport.is_closing():
                self.transport.close()

    return HeaderTimeoutProtocol


def bind(host: str, port: int) -> socket.socket:
    """The listening TCP socket (bound before the network block and before any other process
    is started). Its protocol is named (``IPPROTO_TCP``) because asyncio turns Nagle off only
    on such sockets; without it every response waits ~40 ms for a delayed ACK."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        from bimloc.core.errors import BimlocError

        raise BimlocError(f"cannot listen on {host}:{port}: {exc.strerror}") from None
    return sock


def run(app: Any, sock: socket.socket, header_timeout_s: float, extra_connections: int = 0) -> None:
    """Serve ``app`` on the bound ``sock`` with uvicorn until interrupted: at most 200
    connections at once, plus ``extra_connections`` for long-lived change feeds (which the
    app bounds itself); on shutdown, open feeds get 2 s before they are cut."""
    import uvicorn

    config = uvicorn.Config(
        app,
        log_level="warning",
        timeout_keep_alive=5,
        http=header_timeout_protocol(header_timeout_s),
        limit_concurrency=200 + extra_connections,
        timeout_graceful_shutdown=2,
    )
    uvicorn.Server(config).run(sockets=[sock])
