"""ifcOWL conversion: conformance with IFCtoRDF, the documented divergences, real models."""

from __future__ import annotations

import gzip
import re
from pathlib import Path

import ifcopenshell
import pyoxigraph as ox
import pytest
from conftest import real_model_params, shared

from bimloc.ingest import express
from bimloc.ingest.ifcowl import convert, convert_to_file, real_lexicals, step_real
from bimloc.ingest.ifcowl_conformance import compare, decode_step_string, rdflib_isomorphic
from bimloc.ontology import EXPRESS, IFC4, RDF

OURS = "urn:test:ours/"
TESTS_BASE = "http://linkedbuildingdata.net/ifc/resources/"
REF_BASE = "http://example.org/inst/"
# IFCtoRDF writes NOTHING (not even its header) for these: it aborts the whole file on a
# reference to an entity that is not in it. We keep the valid records (see test below).
ABORTS_ON_DANGLING_REF = {"PiPauwel_IFCtoRDF_test6", "PiPauwel_IFCtoRDF_test15"}


def _pairs() -> list:
    d = Path(__file__).resolve().parents[2] / "shared/data/ifcowl/ifctordf-tests"
    files = sorted(d.glob("*.ifc")) if d.is_dir() else []
    if not files:
        return [pytest.param(None, marks=pytest.mark.skip(reason=f"no IFCtoRDF tests at {d}"))]
    return [pytest.param(p, id=p.stem) for p in files]


def _ours(ifc: Path) -> tuple[bytes, set[int]]:
    f = ifcopenshell.open(str(ifc))
    return convert(f, OURS, source=ifc), {e.id() for e in f}


@pytest.mark.parametrize("ifc", _pairs())
def test_ifctordf_test_pair(ifc: Path) -> None:
    ours, ids = _ours(ifc)
    theirs = ifc.with_suffix(".ttl").read_bytes()
    c = compare(ifc.stem, ours, OURS, theirs, TESTS_BASE, ids)
    if ifc.stem in ABORTS_ON_DANGLING_REF:
        assert c.theirs == 0 and c.ours > 2
        return
    assert c.strict and c.normalised, (c.only_ours, c.only_theirs)
    assert rdflib_isomorphic(ours, OURS, theirs, TESTS_BASE, ids)  # independent check


def test_dangling_reference_keeps_valid_records() -> None:
    """IFCtoRDF drops the whole file for one dangling reference; we drop only the link."""
    ifc = shared("ifcowl/ifctordf-tests/PiPauwel_IFCtoRDF_test6.ifc")  # #1 refers to missing #3
    ours, _ = _ours(ifc)
    assert not list(ox.parse(ifc.with_suffix(".ttl").read_bytes(), format=ox.RdfFormat.TURTLE))
    g = {
        (t.subject.value, t.predicate.value, t.object.value)
        for t in ox.parse(ours, format=ox.RdfFormat.N_TRIPLES)
    }
    assert (OURS + "IfcApplication_1", RDF + "type", IFC4 + "IfcApplication") in g
    assert not any(p.endswith("applicationDeveloper_IfcApplication") for _, p, _ in g)


@pytest.mark.slow
@pytest.mark.parametrize("model", ["AC20-FZK-Haus", "House_Renga"])
def test_reference_model_isomorphic_modulo_documented_bugs(model: str) -> None:
    ifc = shared(f"ifc/{model}.ifc")
    ref = gzip.decompress(shared(f"ifcowl/reference-output/{model}.ifctordf.ttl.gz").read_bytes())
    ours, ids = _ours(ifc)
    # Only the normalised comparison: as written they differ for the documented reasons
    # (the divergence tests below), which the benchmark's compare tool also reports.
    c = compare(model, ours, OURS, ref, REF_BASE, ids, strict=False)
    assert c.normalised and not c.note, (c.note, c.only_ours, c.only_theirs)


def _strings(nt: bytes) -> set[str]:
    return {
        t.object.value
        for t in ox.parse(nt, format=ox.RdfFormat.N_TRIPLES)
        if t.predicate.value == EXPRESS + "hasString"
    }


def test_strings_are_decoded_not_raw_step() -> None:
    """IFCtoRDF writes 'Grundst\\X2\\00FC\\X0\\ck'; an RDF literal should hold the text."""
    ifc = shared("ifc/AC20-FZK-Haus.ifc")
    strings = _strings(convert(ifcopenshell.open(str(ifc)), OURS, source=ifc))
    assert "Grundstück & Umgebung" in strings
    assert not any("\\X2\\" in s for s in strings)
    assert decode_step_string("Gr\\X2\\00F600DF\\X0\\e") == "Größe"


def test_quotes_equals_and_trailing_space_are_kept(tmp_path: Path) -> None:
    """IFCtoRDF deletes ' and = from strings and trims trailing spaces: data loss."""
    p = tmp_path / "q.ifc"
    p.write_text(
        "ISO-10303-21;\nHEADER;\nFILE_DESCRIPTION((''),'2;1');\nFILE_NAME('q','',(''),(''),'','','');\n"
        "FILE_SCHEMA(('IFC4'));\nENDSEC;\nDATA;\n#1=IFCORGANIZATION($,'O''Brien a=b ',$,$,$);\n"
        "ENDSEC;\nEND-ISO-10303-21;\n"
    )
    assert _strings(convert(ifcopenshell.open(str(p)), OURS, source=p)) == {"O'Brien a=b "}


def test_value_nodes_keep_their_attribute_type() -> None:
    """IFCtoRDF types a shared value node by whichever attribute used the value first."""
    ifc = shared("ifc/House_Renga.ifc")
    nt = convert(ifcopenshell.open(str(ifc)), OURS, source=ifc).decode()
    # 2100. is both a coordinate (IfcLengthMeasure) and a positive length somewhere
    assert "IfcLengthMeasure" in nt and "IfcPositiveLengthMeasure" in nt
    g = list(ox.parse(nt.encode(), format=ox.RdfFormat.N_TRIPLES))
    kinds = {}
    for t in g:
        if t.predicate.value == RDF + "type":
            kinds[t.subject.value] = t.object.value.rsplit("#", 1)[-1]
    coord_cells = {t.object.value for t in g if t.predicate.value.endswith("coordinates_IfcCartesianPoint")}
    contents = {
        t.object.value
        for t in g
        if t.subject.value in coord_cells and t.predicate.value.endswith("hasContents")
    }
    assert contents and {kinds[c] for c in contents} == {"IfcLengthMeasure"}


def test_real_spellings_follow_the_file() -> None:
    ifc = shared("ifcowl/ifctordf-tests/PiPauwel_IFCtoRDF_test13.ifc")
    lex = real_lexicals(ifc)
    assert lex[-300.0] == "-300.0" and lex[202.771984] == "202.771984"
    assert step_real(12.0) == "12." and step_real(-0.0) == "-0." and step_real(0.5) == "0.5"


@pytest.mark.parametrize("schema,onto", [("IFC2X3", "IFC2X3_TC1.ttl"), ("IFC4", "IFC4_ADD2_TC1.ttl")])
def test_schema_derived_properties_exist_in_ifcowl(schema: str, onto: str) -> None:
    """Every property and list/value class we derive from EXPRESS is one the ontology defines."""
    import ifcopenshell.ifcopenshell_wrapper as ifcopenshell_wrapper

    path = shared(f"ifcowl/ontology/{onto}")
    ranges: dict[str, str] = {}
    for t in ox.parse(path=str(path), format=ox.RdfFormat.TURTLE):
        if t.predicate.value.endswith("#range"):
            ranges[t.subject.value] = t.object.value
    checked = 0
    for decl in ifcopenshell_wrapper.schema_by_name(schema).declarations():
        if decl.as_entity() is None:
            continue
        for a in express.entity_plan(decl.name(), schema).attributes:
            assert a.prop in ranges, a.prop
            assert ranges[a.prop] == a.range, (a.prop, ranges[a.prop], a.range)
            if isinstance(a.shape, express.Chain | express.Simple):
                assert a.shape.cls == a.range, (a.prop, a.shape)
            checked += 1
    assert checked > 1000


def test_streaming_writes_same_bytes(tmp_path: Path) -> None:
    ifc = shared("ifc/Roof-01_BCAD.ifc")
    f = ifcopenshell.open(str(ifc))
    out = tmp_path / "r.nt"
    n = convert_to_file(f, OURS, out, source=ifc)
    assert out.read_bytes() == convert(f, OURS, source=ifc) and n == out.stat().st_size


@pytest.mark.parametrize("ifc", real_model_params())
def test_real_model_converts(ifc: Path) -> None:
    f = ifcopenshell.open(str(ifc))
    nt = convert(f, OURS, source=ifc)
    n = nt.count(b"\n")
    assert n > 3 * len(list(f))
    text = nt.decode()
    for e in f.by_type("IfcBuildingStorey") + f.by_type("IfcWall")[:5]:
        assert f"<{OURS}{e.is_a()}_{e.id()}> <{RDF}type> <" in text
    el = (f.by_type("IfcWall") or f.by_type("IfcColumn") or f.by_type("IfcSlab"))[0]
    m = re.search(rf"<{re.escape(OURS)}{el.is_a()}_{el.id()}> <[^>]*globalId_IfcRoot> (<[^>]+>) \.", text)
    assert m and f'{m.group(1)} <{EXPRESS}hasString> "{el.GlobalId}"' in text
    if ifc.stat().st_size < 1_000_000:  # a full parse as a syntax check, on the small ones
        assert len(list(ox.parse(nt, format=ox.RdfFormat.N_TRIPLES))) == n


def test_number_keeps_integer_and_real_spellings_apart(tmp_path: Path) -> None:
    """IfcCountMeasure is a NUMBER: IFCtoRDF writes the token as is ("3" vs "3.")."""
    p = tmp_path / "n.ifc"
    p.write_text(
        "ISO-10303-21;\nHEADER;\nFILE_DESCRIPTION((''),'2;1');\nFILE_NAME('n','',(''),(''),'','','');\n"
        "FILE_SCHEMA(('IFC2X3'));\nENDSEC;\nDATA;\n"
        "#1=IFCPROPERTYSINGLEVALUE('a',$,IFCCOUNTMEASURE(3),$);\n"
        "#2=IFCPROPERTYSINGLEVALUE('b',$,IFCCOUNTMEASURE(3.),$);\nENDSEC;\nEND-ISO-10303-21;\n"
    )
    nt = convert(ifcopenshell.open(str(p)), OURS, source=p).decode()
    assert '"3"^^<http://www.w3.org/2001/XMLSchema#double>' in nt
    assert '"3."^^<http://www.w3.org/2001/XMLSchema#double>' in nt
