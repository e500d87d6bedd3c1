"""The browser view's routes: the page at ``/``, its static files under ``/web/`` and the list of
example queries at ``/api/queries``. The page itself only talks to ``/sparql`` and the server's
JSON routes, so these routes hold no data logic and never touch the store.

Static files are read from the package (``query/web``), nothing is fetched from elsewhere; the
page's Content-Security-Policy says so to the browser too (same-origin scripts, styles, fetches).
"""

from __future__ import annotations

from pathlib import Path

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import BaseRoute, Mount, Route
from starlette.staticfiles import StaticFiles

WEB_DIR = Path(__file__).resolve().with_name("web")
# examples/queries at the repository root (the package is installed editable from the tree).
QUERIES_DIR = Path(__file__).resolve().parents[1] / "examples" / "queries"

CSP = (
    "default-src 'none'; script-src 'self'; style-src 'self'; connect-src 'self'; "
    "img-src 'self' data:; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
)
_HEADERS = {"Content-Security-Policy": CSP, "Cache-Control": "no-cache", "Referrer-Policy": "no-referrer"}


def _title(text: str) -> str:
    """The first comment line of a .rq file, which the examples use as their one-line summary."""
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("#"):
            return s.lstrip("#").strip()
        if s:
            break
    return ""


def example_queries(directory: Path = QUERIES_DIR) -> list[dict[str, str]]:
    """``[{name, title, text}]`` for each ``*.rq`` file, sorted by name; none if the folder is absent."""
    if not directory.is_dir():
        return []
    out = []
    for p in sorted(directory.glob("*.rq")):
        text = p.read_text(encoding="utf-8")
        out.append({"name": p.stem, "title": _title(text), "text": text})
    return out


def web_routes(queries_dir: Path = QUERIES_DIR) -> list[BaseRoute]:
    """Routes to add to the server's route list (they claim only ``/``, ``/web`` and ``/api/queries``)."""

    async def index(_request: Request) -> Response:
        return FileResponse(WEB_DIR / "index.html", media_type="text/html", headers=_HEADERS)

    async def queries(_request: Request) -> Response:
        return JSONResponse(example_queries(queries_dir))

    return [
        Route("/", index, methods=["GET", "HEAD"], name="web_index"),
        Route("/api/queries", queries, methods=["GET"], name="web_queries"),
        Mount("/web", app=StaticFiles(directory=WEB_DIR), name="web"),
    ]


def mount_web(app: Starlette, queries_dir: Path = QUERIES_DIR) -> None:
    """Add the page's routes to an existing app (for servers built without ``web_routes``)."""
    app.router.routes.extend(web_routes(queries_dir))
