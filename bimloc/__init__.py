"""bimloc: a knowledge-graph backend that turns a building's IFC model into an RDF map a robot
localizes against, and writes back what the robot used.

Layers (data flows one way): ``bimloc.ingest`` (IFC -> RDF) -> the graph (``bimloc.query``) ->
``bimloc.localizer`` -> the graph. ``bimloc.ontology`` holds the shared vocabulary.
"""

__version__ = "0.1.0"
