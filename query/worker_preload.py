"""Imported by the query workers' fork server only (never by the server itself): it imports
what a worker needs and runs rdflib's SPARQL grammar once, so that every worker forked from
it starts with the grammar already built instead of paying for that on its first query."""

from bimloc.query import geosparql as _geosparql  # noqa: F401  (imported for the fork server)
from bimloc.query import guard, worker_jobs  # noqa: F401

guard.operations("ASK { ?s ?p ?o FILTER(?o < 1) }", update=False)
guard.operations("INSERT { ?s ?p ?o } WHERE { ?s ?p ?o }", update=True)
guard.operations.cache_clear()
