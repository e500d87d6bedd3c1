"""SHACL validation of robot maps against ``shapes.ttl`` (pyshacl), so every map the ingest
writes is checked against one declared contract rather than against what a test happens to probe."""

from __future__ import annotations

from functools import lru_cache

from rdflib import Graph

from bimloc.ontology import data_file


@lru_cache(maxsize=1)
def _shapes() -> Graph:
    return Graph().parse(data_file("shapes.ttl"), format="turtle")


def validate(data: bytes | str | Graph, fmt: str = "nt") -> tuple[bool, str]:
    """(conforms, report text) of a map graph, given as serialised triples (``fmt``) or a Graph.

    No inference: the map states its classes explicitly, so RDFS reasoning would only hide
    missing triples. ``inplace`` skips pyshacl's copy of the data graph (half the time on large
    maps); with no inference nothing is written to it."""
    import pyshacl

    graph = data if isinstance(data, Graph) else Graph().parse(data=data, format=fmt)
    conforms, _report, text = pyshacl.validate(
        graph, shacl_graph=_shapes(), inference="none", advanced=True, inplace=True
    )
    return bool(conforms), str(text)
