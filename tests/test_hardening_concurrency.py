"""One process owns an on-disk store; everyone else goes through it (``bimloc serve``).

A second writer is told clearly that the store is busy (exit 3); a replay that writes its
associations through the endpoint while clients query and an operator toggles features loses
nothing and writes nothing twice, and every query gets an answer."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import threading
import time

import httpx
from hardening_util import BIMLOC, one_line_error, run, served

pytest_plugins = ("hardening_util",)  # the example_run fixture

TOKEN = "hardening-token-1"
PREFIX = "PREFIX blc: <https://w3id.org/bimloc#>\n"


def test_second_writer_is_told_the_store_is_busy(example_run, tmp_path):
    store = tmp_path / "store"
    shutil.copytree(example_run[0], store)
    with served(store, TOKEN):
        p = run("update", "--store", str(store), "-e", "INSERT DATA { <urn:x:a> <urn:x:b> <urn:x:c> }")
        line = one_line_error(p)
        assert p.returncode == 3 and "in use by another process" in line and "bimloc serve" in line
        _, bag, pose = example_run
        p = run("localize", str(bag), "--store", str(store), "--storey", "Level 0", "--initial-pose", *pose)
        assert p.returncode == 3 and "in use by another process" in one_line_error(p)
        # a reader is not refused: it reads a snapshot and says so
        p = run("query", "--store", str(store), "-e", "ASK { ?s ?p ?o }")
        assert p.returncode == 0, p.stderr
        assert "owned by another process" in p.stderr and "true" in p.stdout


def _count(url: str, sparql: str) -> int:
    r = httpx.post(
        url, data={"query": PREFIX + sparql}, headers={"Accept": "application/sparql-results+json"}
    )
    r.raise_for_status()
    return int(r.json()["results"]["bindings"][0]["n"]["value"])


def test_replay_writes_through_the_endpoint_under_load(example_run, tmp_path):
    store_dir, bag, pose = example_run
    store = tmp_path / "store"
    shutil.copytree(store_dir, store)
    with served(store, TOKEN) as url:
        base = url.rsplit("/", 1)[0]
        stop = threading.Event()
        statuses: list[int] = []
        errors: list[str] = []
        toggles: list[int] = []

        def client(i: int) -> None:
            with httpx.Client(timeout=60) as c:
                while not stop.is_set():
                    try:
                        if i % 2:
                            r = c.get(f"{base}/api/near", params={"storey": "Level 0", "x": 15, "y": 1.4})
                        else:
                            r = c.post(url, data={"query": PREFIX + "SELECT (COUNT(*) AS ?n) "
                                                  "WHERE { ?a a blc:Association }"})  # fmt: skip
                        statuses.append(r.status_code)
                    except httpx.HTTPError as exc:
                        errors.append(repr(exc))

        def toggler() -> None:
            auth = {"Authorization": f"Bearer {TOKEN}"}
            with httpx.Client(timeout=60, headers=auth) as c:
                action = "disable"
                while not stop.is_set():
                    r = c.post(f"{base}/api/features/{action}", json={"class": "IfcColumn"})
                    toggles.append(r.status_code)
                    action = "enable" if action == "disable" else "disable"
                    time.sleep(0.2)
                c.post(f"{base}/api/features/enable", json={"class": "IfcColumn"})

        threads = [threading.Thread(target=client, args=(i,)) for i in range(4)]
        threads.append(threading.Thread(target=toggler))
        for t in threads:
            t.start()
        try:
            p = subprocess.run(
                [
                    *BIMLOC,
                    "localize",
                    str(bag),
                    "--store",
                    url,
                    "--storey",
                    "Level 0",
                    "--initial-pose",
                    *pose,
                    "--run-id",
                    "loaded",
                ],
                capture_output=True,
                text=True,
                timeout=240,
                env={**os.environ, "BIMLOC_UPDATE_TOKEN": TOKEN},
            )
        finally:
            stop.set()
            for t in threads:
                t.join(60)
        assert p.returncode == 0, p.stderr
        reported = int(p.stdout.split(" associations")[0].rsplit(" ", 1)[-1])
        assert reported > 50, p.stdout
        graph = "<https://w3id.org/bimloc/graph/run/loaded>"
        nodes = _count(
            url, f"SELECT (COUNT(DISTINCT ?a) AS ?n) WHERE {{ GRAPH {graph} {{ ?a a blc:Association }} }}"
        )
        # exactly once: one node per association, each with one feature and one scan index (pose
        # estimates and wall offsets use these properties too, so count the associations' own)
        features = _count(
            url,
            f"SELECT (COUNT(*) AS ?n) WHERE {{ GRAPH {graph} {{ ?a a blc:Association ; blc:ofFeature ?f }} }}",
        )
        scans = _count(
            url,
            f"SELECT (COUNT(*) AS ?n) WHERE {{ GRAPH {graph} {{ ?a a blc:Association ; blc:scanIndex ?s }} }}",
        )
        assert nodes == features == scans == reported
        label = httpx.post(
            url,
            data={
                "query": f"SELECT ?l WHERE {{ GRAPH {graph} {{ ?r <http://www.w3.org/2000/01/rdf-schema#label> ?l }} }}"
            },
            headers={"Accept": "application/sparql-results+json"},
        ).json()["results"]["bindings"]
        assert json.loads(label[0]["l"]["value"])["associations"] == reported
        p = run("explain", "--store", url, "--run", "loaded", "--format", "json")
        assert p.returncode == 0, p.stderr
        report = json.loads(p.stdout)
        assert report["complete"] and sum(e["associations"] for e in report["elements"]) == reported
    assert not errors, errors[:3]
    assert statuses and set(statuses) <= {200, 503}, sorted(set(statuses))
    assert toggles and set(toggles) == {200}, sorted(set(toggles))
