"""Per-file conformance table: our ifcOWL against IFCtoRDF's own output.

For every ``ifctordf-tests/*.ifc`` -> ``.ttl`` pair and both ``reference-output`` models, prints
whether the two graphs are isomorphic as written ("strict") and once the documented IFCtoRDF
bugs are applied to a copy ("normalised"; see ``bimloc.ingest.ifcowl_conformance``), with
triple counts, a first differing triple, and the counts that match.

Run: ``.venv/bin/python benchmarks/compare_ifctordf.py [--quick]`` (``--quick`` skips the two
large models).
"""

from __future__ import annotations

import argparse
import gzip
import time
from pathlib import Path

import ifcopenshell

from bimloc.ingest.ifcowl import convert
from bimloc.ingest.ifcowl_conformance import compare

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
OURS = "urn:bimloc:conformance/"
# Why a pair cannot match (IFCtoRDF's side is wrong); each is also a test in tests/.
KNOWN = {
    "PiPauwel_IFCtoRDF_test6": "IFCtoRDF wrote nothing (dangling #3); we keep the valid record",
    "PiPauwel_IFCtoRDF_test15": "IFCtoRDF wrote nothing (dangling #31); we keep the valid record",
}


def pairs(quick: bool) -> list[tuple[Path, Path, str]]:
    tests = DATA / "ifcowl" / "ifctordf-tests"
    out = [
        (p, p.with_suffix(".ttl"), "http://linkedbuildingdata.net/ifc/resources/")
        for p in sorted(tests.glob("*.ifc"))
    ]
    if not quick:
        for m in ("AC20-FZK-Haus", "House_Renga"):
            ref = DATA / "ifcowl" / "reference-output" / f"{m}.ifctordf.ttl.gz"
            out.append((DATA / "ifc" / f"{m}.ifc", ref, "http://example.org/inst/"))
    return out


def main(quick: bool) -> None:
    rows = []
    print(f"{'file':<28} {'ours':>8} {'IFCtoRDF':>8} {'strict':>6} {'normalised':>10} {'s':>5}  note")
    for ifc, ttl, base in pairs(quick):
        if not (ifc.is_file() and ttl.is_file()):
            print(f"{ifc.stem:<28} missing")
            continue
        t0 = time.perf_counter()
        f = ifcopenshell.open(str(ifc))
        ours = convert(f, OURS, source=ifc)
        theirs = gzip.decompress(ttl.read_bytes()) if ttl.suffix == ".gz" else ttl.read_bytes()
        c = compare(ifc.stem, ours, OURS, theirs, base, {e.id() for e in f}, sample=1)
        note = KNOWN.get(ifc.stem, c.note)
        if not c.normalised and not note:
            diff = (c.only_ours or c.only_theirs or [("", "", "")])[0]
            note = f"first difference: {diff}"[:160]
        print(
            f"{ifc.stem:<28} {c.ours:>8} {c.theirs:>8} {'yes' if c.strict else 'no':>6}"
            f" {'yes' if c.normalised else 'no':>10} {time.perf_counter() - t0:>5.1f}  {note}"
        )
        rows.append((ifc.parent.name, c))
    for group in ("ifctordf-tests", "ifc"):
        got = [c for g, c in rows if g == group]
        if got:
            print(
                f"{group}: strict {sum(c.strict for c in got)}/{len(got)},"
                f" normalised {sum(c.normalised for c in got)}/{len(got)}"
            )


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="skip the two large reference models")
    main(ap.parse_args().quick)
