"""The browser view's routes, without a browser: page, static files, example query list."""

from __future__ import annotations

import re
from pathlib import Path

from starlette.applications import Starlette
from starlette.testclient import TestClient

from bimloc.query.webapp import QUERIES_DIR, WEB_DIR, example_queries, mount_web, web_routes


def client(queries_dir: Path = QUERIES_DIR) -> TestClient:
    return TestClient(Starlette(routes=web_routes(queries_dir)))


def test_index_is_served_with_a_same_origin_policy() -> None:
    r = client().get("/")
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/html")
    assert 'id="plan"' in r.text and 'id="yasgui"' in r.text and "/web/vendor/yasgui/yasgui.min.js" in r.text
    csp = r.headers["content-security-policy"]
    assert "script-src 'self'" in csp and "connect-src 'self'" in csp


def test_every_file_the_page_references_is_served_and_nothing_comes_from_elsewhere() -> None:
    c = client()
    html = c.get("/").text
    refs = set(re.findall(r'(?:src|href)="([^"]+)"', html))
    # ES module imports pull in the other scripts.
    for js in WEB_DIR.glob("*.js"):
        refs |= {f"/web/{m}" for m in re.findall(r'from "\./([\w.]+)"', js.read_text())}
    local = {r for r in refs if not r.startswith("data:")}
    assert {"/web/app.js", "/web/style.css", "/web/wkt.js", "/web/plan.js"} <= local
    for ref in sorted(local):
        assert ref.startswith("/web/"), f"page refers to {ref} outside its own files"
        assert c.get(ref).status_code == 200, ref
    for js in WEB_DIR.glob("*.js"):
        assert not re.search(
            r"https?://(?!w3id\.org|www\.w3\.org|www\.opengis\.net|standards\.buildingsmart)", js.read_text()
        ), js


def test_static_files_refuse_paths_outside_the_web_folder() -> None:
    c = client()
    assert c.get("/web/../webapp.py").status_code == 404
    assert c.get("/web/%2e%2e/webapp.py").status_code == 404
    assert c.get("/web/nope.js").status_code == 404


def test_example_queries_are_listed_with_their_first_comment_as_title(tmp_path: Path) -> None:
    (tmp_path / "b-walls.rq").write_text("# Walls of a storey\nSELECT * WHERE { ?s ?p ?o }\n")
    (tmp_path / "a-count.rq").write_text("SELECT (COUNT(*) AS ?n) WHERE { ?s ?p ?o }\n")
    (tmp_path / "notes.txt").write_text("not a query")
    got = client(tmp_path).get("/api/queries").json()
    assert [q["name"] for q in got] == ["a-count", "b-walls"]
    assert got[0]["title"] == "" and got[1]["title"] == "Walls of a storey"
    assert got[1]["text"].startswith("# Walls")


def test_missing_queries_folder_gives_an_empty_list(tmp_path: Path) -> None:
    assert client(tmp_path / "absent").get("/api/queries").json() == []
    assert example_queries(tmp_path / "absent") == []


def test_repository_examples_are_all_listed() -> None:
    names = sorted(p.stem for p in QUERIES_DIR.glob("*.rq"))
    assert [q["name"] for q in client().get("/api/queries").json()] == names


def test_mount_web_adds_the_routes_to_an_existing_app() -> None:
    app = Starlette()
    mount_web(app)
    c = TestClient(app)
    assert c.get("/").status_code == 200
    assert c.get("/web/app.js").headers["content-type"].split(";")[0] in (
        "text/javascript",
        "application/javascript",
    )
