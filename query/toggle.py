"""Switching map features off and on for a sensor, recorded with PROV so a switch can be undone.

Disable removes ``blc:perceivable_by <sensor>`` and adds ``blc:disabled_for <sensor>`` in the
feature's own graph; enable reverses that. Each switch is ONE SPARQL Update that also writes its
record into ``TOGGLE_GRAPH``, so the switch and its record are atomic (both or neither)::

    <toggle/ID> a prov:Activity, blc:FeatureToggle ; blc:action "disable" ; blc:sensor <sensor> ;
        prov:wasAssociatedWith <agent/NAME> ; prov:startedAtTime "..."^^xsd:dateTime ;
        blc:affected <feature>, ... ; [blc:undoes <toggle/EARLIER>] .

The same update moves the change log's counter (:mod:`bimloc.query.changes`) and numbers the
switch with it, so robots polling an endpoint without push read one number to see it.
Only features that actually changed are ``blc:affected``, so undo reverses exactly those. The
selection is IRIs (as pyoxigraph-serialised terms in VALUES), an IFC class (bound as a term),
or an operator's SPARQL pattern over ``?feature`` (their own query text, like ``bimloc query``).
"""

from __future__ import annotations

import datetime as dt
import getpass
import os
import uuid
from collections.abc import Sequence
from dataclasses import dataclass

import pyoxigraph as ox

from bimloc import ontology
from bimloc.core.errors import BimlocError
from bimloc.query.changes import bump_text
from bimloc.query.guard import refuse_remote_access
from bimloc.query.map import switched
from bimloc.query.store import GraphStore, Term

FEATURE_TOGGLE = ontology.BLC + "FeatureToggle"
ACTION = ontology.BLC + "action"
SENSOR = ontology.BLC + "sensor"
AFFECTED = ontology.BLC + "affected"
UNDOES = ontology.BLC + "undoes"
ACTIONS = ("disable", "enable")


@dataclass(frozen=True, slots=True)
class Selection:
    """Which features a switch applies to: any combination narrows (they are joined)."""

    iris: tuple[str, ...] = ()
    ifc_class: str | None = None
    where: str | None = None

    def pattern(self) -> str:
        """The SPARQL pattern binding ``?feature`` to the selected features (IRIs, class, ``--where``)."""
        parts = []
        if self.iris:
            parts.append(values_of(self.iris))
        if self.ifc_class:
            parts.append("?feature blc:represents/blc:ifcClass ?ifcClass .")
        if self.where:
            parts.append(f"{{ {self.where} }}")
        if not parts:
            raise BimlocError("say which features: IRIs, --class or --where")
        return "\n  ".join(parts)

    def bindings(self) -> dict[str, Term]:
        """The values the pattern takes as bindings (the IFC class), never spliced into it."""
        b: dict[str, Term] = {}
        if self.ifc_class:
            b["ifcClass"] = ox.Literal(self.ifc_class)
        return b


@dataclass(frozen=True, slots=True)
class Toggle:
    """One switch as recorded: its PROV activity IRI, the action, the sensor and the features it
    changed."""

    activity: str
    action: str
    sensor: str
    features: tuple[str, ...]


def agent_name(agent: str | None = None) -> str:
    """Who switched: ``--agent``, else ``BIMLOC_AGENT``, else the login name."""
    if agent:
        return agent
    if os.environ.get("BIMLOC_AGENT"):
        return os.environ["BIMLOC_AGENT"]
    try:
        return getpass.getuser()
    except (KeyError, OSError):
        return "unknown"


def sensor_iri(sensor: str) -> str:
    iri = ontology.SENSORS.get(sensor, sensor)
    try:
        ox.NamedNode(iri)
    except ValueError:
        raise BimlocError(
            f"unknown sensor {sensor!r} (a name such as {', '.join(ontology.SENSORS)}, or an IRI)"
        ) from None
    return iri


def values_of(iris: Sequence[str]) -> str:
    """``VALUES ?feature {...}`` with each IRI checked and written by pyoxigraph (no user text)."""
    terms = []
    for iri in iris:
        try:
            terms.append(str(ox.NamedNode(iri)))
        except ValueError as exc:
            raise BimlocError(f"not an IRI: {iri!r} ({exc})") from None
    return f"VALUES ?feature {{ {' '.join(terms)} }}"


def _switch_update(action: str, pattern: str, undoes: bool) -> str:
    src, dst = (
        (ontology.PERCEIVABLE_BY, ontology.DISABLED_FOR)
        if action == "disable"
        else (ontology.DISABLED_FOR, ontology.PERCEIVABLE_BY)
    )
    undo = "blc:undoes ?undone ;" if undoes else ""
    log_old, log_new, log_where = bump_text()  # the change log moves with the switch, or not at all
    return (
        ontology.sparql_prefixes()
        + f"""
DELETE {{ GRAPH ?g {{ ?feature <{src}> ?sensor }} {log_old} }}
INSERT {{
  GRAPH ?g {{ ?feature <{dst}> ?sensor }}
  GRAPH ?toggles {{
    ?act a prov:Activity, blc:FeatureToggle ; blc:action ?action ; blc:sensor ?sensor ; {undo}
         prov:wasAssociatedWith ?agent ; prov:startedAtTime ?time ; blc:affected ?feature ;
         <{ontology.CHANGE_NUMBER}> ?number .
    ?agent a prov:Agent ; rdfs:label ?agentName .
  }}
  {log_new}
}}
WHERE {{
  GRAPH ?g {{ ?feature <{src}> ?sensor }}
  {pattern}
  {log_where}
}}"""
    )


def switch(
    store: GraphStore,
    action: str,
    selection: Selection,
    sensor: str = "lidar2d",
    agent: str | None = None,
) -> Toggle:
    """Disable or enable the selected features for ``sensor`` in one atomic update.

    The selection is resolved by a query first (queries see all graphs as one default graph,
    updates do not), then one update flips those features that are still in the source state
    and records exactly the ones it flipped."""
    if action not in ACTIONS:
        raise BimlocError(f"unknown action {action!r} (use disable or enable)")
    # IRIs alone need no query first: the update flips only features in the source state (as
    # an undo's IRIs do), which saves an endpoint's round trip on a BIM engineer's switch
    only_iris = selection.iris and not (selection.ifc_class or selection.where)
    iris = sorted(set(selection.iris)) if only_iris else select(store, selection)
    return _apply(store, action, iris, sensor_iri(sensor), agent, undoes=None)


def select(store: GraphStore, selection: Selection) -> list[str]:
    """Feature IRIs matching a selection."""
    text = f"{ontology.sparql_prefixes()}SELECT DISTINCT ?feature ?ifcClass WHERE {{\n  ?feature a blc:ObjectFeatureRepresentation .\n  {selection.pattern()}\n}}"
    rows = store.select(_checked(text, selection), selection.bindings())
    return sorted({r["feature"].value for r in rows})


def _checked(text: str, selection: Selection | None) -> str:
    """``text`` once the endpoint's guard (on rdflib's parse of this exact text) finds no
    ``SERVICE`` or ``LOAD`` in it: an operator's ``--where`` pattern is spliced into it."""
    if selection is not None and selection.where:
        refuse_remote_access(text, update=False)
    return text


def _apply(
    store: GraphStore, action: str, iris: Sequence[str], sensor: str, agent: str | None, undoes: str | None
) -> Toggle:
    name = agent_name(agent)
    act = f"{ontology.BASE}toggle/{uuid.uuid4().hex}"
    if not iris:
        return Toggle(act, action, sensor, ())
    bindings: dict[str, Term] = {
        "act": ox.NamedNode(act),
        "action": ox.Literal(action),
        "sensor": ox.NamedNode(sensor),
        "agent": ox.NamedNode(f"{ontology.BASE}agent/{ontology.slug(name)}"),
        "agentName": ox.Literal(name),
        "time": ox.Literal(
            dt.datetime.now(dt.timezone.utc).isoformat(), datatype=ox.NamedNode(ontology.XSD + "dateTime")
        ),
        "toggles": ox.NamedNode(ontology.TOGGLE_GRAPH),
    }
    if undoes:
        bindings["undone"] = ox.NamedNode(undoes)
    before = store.map_generation
    # an embedded store keeps its spatial indexes through a switch (only perceivable_by moves)
    store.switch_update(_switch_update(action, values_of(iris), undoes is not None), bindings)
    done = Toggle(act, action, sensor, affected(store, act))
    switched(store, before, done.features)
    return done


def affected(store: GraphStore, activity: str) -> tuple[str, ...]:
    """The features one switch changed, as the toggle graph recorded them."""
    # pyoxigraph substitutes only projected variables: ?act is projected on purpose.
    rows = store.select(
        f"SELECT ?act ?f WHERE {{ GRAPH <{ontology.TOGGLE_GRAPH}> {{ ?act <{AFFECTED}> ?f }} }} ORDER BY ?f",
        {"act": ox.NamedNode(activity)},
    )
    return tuple(r["f"].value for r in rows)


_HISTORY = (
    ontology.sparql_prefixes()
    + """
SELECT ?act ?action ?sensor ?agentName ?time (COUNT(?f) AS ?n) ?undoes ?undoneBy WHERE {
  GRAPH <TOGGLES> {
    ?act a blc:FeatureToggle ; blc:action ?action ; blc:sensor ?sensor ; prov:startedAtTime ?time ;
         prov:wasAssociatedWith ?agent .
    OPTIONAL { ?agent rdfs:label ?agentName }
    OPTIONAL { ?act blc:affected ?f }
    OPTIONAL { ?act blc:undoes ?undoes }
    OPTIONAL { ?undoneBy blc:undoes ?act }
  }
} GROUP BY ?act ?action ?sensor ?agentName ?time ?undoes ?undoneBy ORDER BY DESC(?time)
""".replace("TOGGLES", ontology.TOGGLE_GRAPH)
)


def history(store: GraphStore) -> list[dict[str, Term]]:
    """Every recorded switch, newest first."""
    rows = store.select(_HISTORY)
    return rows


def undo(store: GraphStore, activity: str | None = None, agent: str | None = None) -> Toggle:
    """Reverse a switch (default: the newest one not undone and not itself an undo)."""
    rows = history(store)
    if activity is None:
        candidates = [r for r in rows if "undoes" not in r and "undoneBy" not in r]
        if not candidates:
            raise BimlocError("no feature switch to undo", store.location)
        row = candidates[0]
    else:
        found = [r for r in rows if r["act"].value == activity]
        if not found:
            raise BimlocError(f"no feature switch {activity!r} recorded", store.location)
        row = found[0]
        if "undoneBy" in row:
            raise BimlocError(f"{activity} was already undone by {row['undoneBy'].value}", store.location)
    reverse = "enable" if row["action"].value == "disable" else "disable"
    done = row["act"].value
    return _apply(store, reverse, affected(store, done), row["sensor"].value, agent, undoes=done)


_LIST = (
    ontology.sparql_prefixes()
    + """
SELECT ?feature ?kind ?element ?globalId ?ifcClass ?state ?sensor WHERE {
  ?feature a blc:ObjectFeatureRepresentation ; a ?kind ; blc:represents ?element .
  VALUES ?kind { blc:WallFaceFeature blc:CornerFeature blc:ColumnFeature }
  OPTIONAL { ?element blc:globalId ?globalId }
  OPTIONAL { ?element blc:ifcClass ?ifcClass }
  BIND(IF(EXISTS { ?feature blc:perceivable_by ?sensor }, "on",
          IF(EXISTS { ?feature blc:disabled_for ?sensor }, "disabled", "not perceivable")) AS ?state)
  SELECTION
} ORDER BY ?ifcClass ?feature
"""
)


def list_features(
    store: GraphStore, sensor: str = "lidar2d", selection: Selection | None = None
) -> list[dict[str, Term]]:
    """Features (optionally a selection) with their state for ``sensor``: on, disabled, or not
    perceivable at all (the ontology's rules never made them so)."""
    sel = selection if selection and (selection.iris or selection.ifc_class or selection.where) else None
    text = _LIST.replace("SELECTION", sel.pattern() if sel else "")
    rows = store.select(
        _checked(text, sel), {**(sel.bindings() if sel else {}), "sensor": ox.NamedNode(sensor_iri(sensor))}
    )
    first: dict[str, dict[str, Term]] = {}
    for r in rows:  # a corner represents several elements: one row per feature
        first.setdefault(r["feature"].value, r)
    return list(first.values())


def parse_selection(iris: Sequence[str], ifc_class: str | None, where: str | None) -> Selection:
    return Selection(iris=tuple(iris), ifc_class=ifc_class or None, where=where or None)
