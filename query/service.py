"""The SPARQL 1.1 Service Description of ``bimloc serve`` (the ``sd:`` vocabulary), answered
to a GET of the endpoint without a query, as the Protocol recommends.

It says what a client can rely on: SPARQL 1.1 Query (and Update when a token is set), the
result and RDF formats offered, the union default graph, the GeoSPARQL extension functions,
and where the Graph Store Protocol is. It is built from constants and the function table, so
it costs no store access.
"""

from __future__ import annotations

import pyoxigraph as ox

SD = "http://www.w3.org/ns/sparql-service-description#"
FORMATS = "http://www.w3.org/ns/formats/"
RDF_TYPE = ox.NamedNode("http://www.w3.org/1999/02/22-rdf-syntax-ns#type")
RESULT_FORMATS = (
    "SPARQL_Results_JSON",
    "SPARQL_Results_XML",
    "SPARQL_Results_CSV",
    "SPARQL_Results_TSV",
    "Turtle",
    "N-Triples",
    "RDF_XML",
    "JSON-LD",
)
GRAPH_STORE_FORMATS = ("Turtle", "N-Triples", "RDF_XML", "JSON-LD", "TriG", "N-Quads")


def _sd(name: str) -> ox.NamedNode:
    return ox.NamedNode(SD + name)


def description(endpoint: str, graph_store: str, writable: bool) -> list[ox.Triple]:
    """The service's triples; ``endpoint`` and ``graph_store`` are the absolute URLs."""
    from bimloc.query.geosparql.functions import functions

    svc = ox.NamedNode(endpoint)
    out = [
        ox.Triple(svc, RDF_TYPE, _sd("Service")),
        ox.Triple(svc, _sd("endpoint"), svc),
        ox.Triple(svc, _sd("supportedLanguage"), _sd("SPARQL11Query")),
        ox.Triple(svc, _sd("feature"), _sd("UnionDefaultGraph")),
        ox.Triple(
            svc, _sd("defaultEntailmentRegime"), ox.NamedNode("http://www.w3.org/ns/entailment/Simple")
        ),
    ]
    if writable:
        out.append(ox.Triple(svc, _sd("supportedLanguage"), _sd("SPARQL11Update")))
    out += [ox.Triple(svc, _sd("resultFormat"), ox.NamedNode(FORMATS + f)) for f in RESULT_FORMATS]
    out += [ox.Triple(svc, _sd("inputFormat"), ox.NamedNode(FORMATS + f)) for f in GRAPH_STORE_FORMATS]
    out += [ox.Triple(svc, _sd("extensionFunction"), f) for f in sorted(functions(), key=str)]
    dataset, default = ox.BlankNode(), ox.BlankNode()
    out += [
        ox.Triple(svc, _sd("defaultDataset"), dataset),
        ox.Triple(dataset, RDF_TYPE, _sd("Dataset")),
        ox.Triple(dataset, _sd("defaultGraph"), default),
        ox.Triple(default, RDF_TYPE, _sd("Graph")),
        # no standard term names a Graph Store endpoint: seeAlso points clients at it
        ox.Triple(
            dataset, ox.NamedNode("http://www.w3.org/2000/01/rdf-schema#seeAlso"), ox.NamedNode(graph_store)
        ),
    ]
    return out
