"""The browser view end to end: `bimloc serve` as a real process, Debian's headless chromium as
the user. Pick the storey, click a wall, read its GlobalId, switch it off with the token, see it
greyed and gone from the robot's `near`, run a SPARQL query in YASGUI; and without the token
the page cannot change anything. Screenshots are kept under out/test-artefacts/web/."""

from __future__ import annotations

import json
import re
from collections.abc import Iterator

import httpx
import pyoxigraph as ox
import pytest
from web_e2e import browser
from web_e2e.store import Prepared, prepare_store

from bimloc import ontology

pytestmark = pytest.mark.usefixtures("_browser_available")
TOKEN = "web-e2e-token-4711"


@pytest.fixture(scope="module")
def _browser_available() -> None:
    browser.require_browser()


@pytest.fixture(scope="module")
def prepared(tmp_path_factory: pytest.TempPathFactory) -> Prepared:
    browser.require_browser()
    return prepare_store(tmp_path_factory.mktemp("web-e2e"))


@pytest.fixture(scope="module")
def server(prepared: Prepared) -> Iterator[str]:
    with browser.serving(prepared.store, TOKEN, prepared.store.parent / "serve.log") as base:
        yield base


@pytest.fixture(scope="module")
def driver():
    browser.require_browser()
    d = browser.chrome()
    try:
        yield d
    finally:
        d.quit()


def sparql(base: str, text: str) -> list[dict[str, str]]:
    r = httpx.post(
        base + "/sparql",
        data={"query": ontology.sparql_prefixes() + text},
        headers={"Accept": "application/sparql-results+json"},
        timeout=30,
    )
    r.raise_for_status()
    return [{k: v["value"] for k, v in b.items()} for b in r.json()["results"]["bindings"]]


def term(iri: str) -> str:
    return str(ox.NamedNode(iri))  # validated and serialised by pyoxigraph, not spliced text


def near_ids(base: str, storey: str, x: float, y: float, radius: float) -> set[str]:
    """Feature IRIs the robot's `near` query returns now (the server's /api/near runs the same
    `bimloc.query.map.near` as `bimloc near`, on the store object the switches changed)."""
    r = httpx.get(base + "/api/near", params={"storey": storey, "x": x, "y": y, "radius": radius}, timeout=30)
    r.raise_for_status()
    return {row["feature"] for row in r.json()["features"]}


def cli_near_ids(base: str, storey: str, x: float, y: float, radius: float) -> set[str]:
    """The same question through `bimloc near`, with the running server as its store."""
    out = browser.bimloc(
        "near",
        "--store",
        base + "/sparql",
        "--storey",
        storey,
        "--pose",
        str(x),
        str(y),
        "0",
        "--radius",
        str(radius),
        "--format",
        "json",
    ).stdout
    return {r["feature"] for r in json.loads(out)}


def pick_storey(driver, base: str) -> tuple[str, str]:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    browser.open_page(driver, base)
    sel = Select(driver.find_element(By.ID, "storey"))
    assert sel.options, "no storey in the picker"
    label = sel.options[0].text
    sel.select_by_visible_text(label)
    browser.wait(
        driver,
        lambda d: int(d.find_element(By.ID, "plan").get_attribute("data-features") or 0) > 0,
        what="plan drawn",
    )
    return sel.first_selected_option.get_attribute("value"), label


def a_wall_face(driver) -> tuple[str, str]:
    """(feature IRI, element IRI) of a perceivable, non-glass wall face on the plan."""
    from selenium.webdriver.common.by import By

    paths = driver.find_elements(By.CSS_SELECTOR, "path.k-wall_face:not(.glass):not(.off)")
    assert paths, "no wall face drawn"
    p = paths[len(paths) // 2]
    return p.get_attribute("data-iri"), p.get_attribute("data-el")


def test_pick_click_switch_off_and_query(server: str, driver) -> None:
    from selenium.webdriver.common.by import By

    storey, _label = pick_storey(driver, server)
    first_draw = driver.find_element(By.ID, "plan").get_attribute("data-first-draw-ms")
    print(
        f"first draw: {first_draw} ms for {driver.find_element(By.ID, 'plan').get_attribute('data-features')} features"
    )
    face, element = a_wall_face(driver)
    [expected] = sparql(server, f"SELECT ?gid WHERE {{ {term(element)} blc:globalId ?gid }}")

    browser.click_feature(driver, face)
    browser.wait(
        driver,
        lambda d: browser.text_of(d, "el-gid") == expected["gid"],
        what="the wall's GlobalId in the panel",
    )
    assert "Wall" in driver.find_element(By.ID, "element").text  # its IFC class
    assert driver.find_element(By.ID, "mode").text == "Read-only"
    assert driver.find_element(By.ID, "el-disable").get_attribute("disabled") is not None

    # The robot sees the face before the switch...
    [mid] = sparql(server, f"SELECT ?wkt WHERE {{ {term(face)} geo:hasGeometry/geo:asWKT ?wkt }}")
    xs = [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?(?:[eE]-?\d+)?", ontology.split_wkt(mid["wkt"])[1])]
    x, y = (xs[0] + xs[-2]) / 2, (xs[1] + xs[-1]) / 2
    assert face in near_ids(server, storey, x, y, 0.5)
    assert face in cli_near_ids(server, storey, x, y, 0.5)

    # ...then the token goes in (memory only: not in the URL), the wall is switched off.
    driver.find_element(By.ID, "token").send_keys(TOKEN)
    driver.find_element(By.ID, "token-use").click()
    browser.wait(
        driver, lambda d: d.find_element(By.ID, "mode").text == "Updates enabled", what="token accepted"
    )
    assert TOKEN not in driver.current_url
    assert TOKEN not in json.dumps(
        driver.execute_script("return [localStorage, sessionStorage, document.cookie]")
    )
    browser.click_enabled(driver, "el-disable")
    browser.wait(
        driver,
        lambda d: (
            "off" in d.find_element(By.CSS_SELECTOR, f'path.feat[data-iri="{face}"]').get_attribute("class")
        ),
        what="the face greyed",
    )
    colour = driver.execute_script(
        "return getComputedStyle(document.querySelector(`path.feat[data-iri='${arguments[0]}']`)).strokeDasharray",
        face,
    )
    assert colour not in ("", "none")  # drawn dashed: disabled
    browser.shot(driver, "wall-disabled")
    assert face not in near_ids(server, storey, x, y, 0.5)
    assert face not in cli_near_ids(server, storey, x, y, 0.5)
    [state] = sparql(server, f"SELECT ?s WHERE {{ {term(face)} blc:disabled_for ?s }}")
    assert state["s"] == ontology.LIDAR2D

    # Enabling from the page gives it back (and leaves the store as the next test expects).
    browser.click_enabled(driver, "el-enable")
    browser.wait(
        driver,
        lambda d: (
            "off"
            not in d.find_element(By.CSS_SELECTOR, f'path.feat[data-iri="{face}"]').get_attribute("class")
        ),
        what="the face perceivable again",
    )
    assert face in near_ids(server, storey, x, y, 0.5)

    # SPARQL box: an example query (or a count when there are none) gives rows in a table.
    run_sparql_box(driver)
    driver.execute_script("document.getElementById('sparql').scrollIntoView()")
    browser.shot(driver, "sparql")
    print("browser console:\n" + "\n".join(browser.console(driver)))


def run_in_box(driver, text: str | None = None):
    """Run `text` (typed into YASGUI's editor) or, with None, the first example query, with
    YASGUI's run button; the YASGUI box (its data-state/data-rows say how it went)."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support.ui import Select

    root = driver.find_element(By.ID, "yasgui")
    browser.wait(
        driver, lambda d: d.find_elements(By.CSS_SELECTOR, "#yasgui .CodeMirror"), what="YASGUI editor"
    )
    if text is None:
        examples = Select(driver.find_element(By.ID, "examples"))
        assert len(examples.options) > 1, "no example queries offered"
        examples.select_by_index(1)
    else:
        driver.find_element(By.CSS_SELECTOR, "#yasgui .CodeMirror").click()
        editor = driver.find_element(By.CSS_SELECTOR, "#yasgui .CodeMirror textarea")
        editor.send_keys(Keys.CONTROL, "a")
        editor.send_keys(Keys.DELETE)
        editor.send_keys(text)
    typed = driver.execute_script("return window.bimlocYasgui.getTab().getYasqe().getValue()")
    assert typed.strip(), "no query text in the editor"
    if text is not None:  # the editor may close brackets itself: what it holds must still be the query
        assert " ".join(typed.split()).startswith(" ".join(text.split())[:20]), typed
    driver.execute_script("document.getElementById('yasgui').dataset.state = 'idle'")
    driver.find_element(By.CSS_SELECTOR, "#yasgui .yasqe_queryButton").click()
    browser.wait(
        driver, lambda _d: root.get_attribute("data-state") in ("done", "error"), what="query result"
    )
    return root


def run_sparql_box(driver) -> None:
    from selenium.webdriver.common.by import By

    box = run_in_box(driver)
    assert box.get_attribute("data-state") == "done", box.text
    assert int(box.get_attribute("data-rows")) > 0
    assert box.find_elements(By.CSS_SELECTOR, ".yasr table tbody tr"), "no result table"
    # a query typed into the editor, run, shown as a table
    box = run_in_box(driver, "SELECT ?storey WHERE { ?storey a <https://w3id.org/bot#Storey> }")
    assert box.get_attribute("data-state") == "done", box.text
    browser.wait(
        driver, lambda d: d.find_elements(By.CSS_SELECTOR, "#yasgui .yasr table tbody tr"), what="result rows"
    )
    # YASGUI stores no tabs or queries (its persistence is off; its public prefix list and the
    # table's page size may stay), and the token is nowhere in the browser's storage
    stored = driver.execute_script("return Object.assign({}, localStorage, sessionStorage)")
    assert not [k for k in stored if k.startswith(("yagui", "yasqe", "yasr"))], sorted(stored)
    assert TOKEN not in json.dumps(stored) and "Storey" not in json.dumps(stored)


def test_without_the_token_the_page_is_read_only(server: str, driver) -> None:
    from selenium.webdriver.common.by import By

    pick_storey(driver, server)  # a fresh load: the token typed before is gone
    assert driver.find_element(By.ID, "mode").text == "Read-only"
    face, _ = a_wall_face(driver)
    browser.click_feature(driver, face)
    browser.wait(driver, lambda d: d.find_elements(By.ID, "el-gid"), what="element panel")
    buttons = driver.find_elements(By.CSS_SELECTOR, "button.toggle")
    assert buttons and all(b.get_attribute("disabled") is not None for b in buttons)
    assert "read-only" in driver.find_element(By.ID, "element").text.lower()

    # The SPARQL box sends queries only: an update typed into it is refused, nothing changes.
    before = sparql(server, "SELECT (COUNT(*) AS ?n) WHERE { ?s ?p ?o }")[0]["n"]
    box = run_in_box(driver, "DELETE WHERE { ?s ?p ?o }")
    assert box.get_attribute("data-state") == "error"
    assert sparql(server, "SELECT (COUNT(*) AS ?n) WHERE { ?s ?p ?o }")[0]["n"] == before

    # And the switch route itself refuses a request without the token.
    status = driver.execute_async_script(
        """const done = arguments[arguments.length - 1];
        fetch('/api/features/disable', {method: 'POST', headers: {'Content-Type': 'application/json'},
          body: JSON.stringify({features: [arguments[0]]})}).then(r => done(r.status), e => done(String(e)));""",
        face,
    )
    assert status in (401, 403)
    assert "off" not in driver.find_element(By.CSS_SELECTOR, f'path.feat[data-iri="{face}"]').get_attribute(
        "class"
    )

    # A wrong token is refused by the server and the page stays read-only.
    driver.find_element(By.ID, "token").send_keys("not-" + TOKEN)
    driver.find_element(By.ID, "token-use").click()
    browser.wait(driver, lambda d: "refused" in d.find_element(By.ID, "status").text, what="token refused")
    assert driver.find_element(By.ID, "mode").text == "Read-only"
    toggles = driver.find_elements(By.CSS_SELECTOR, "button.toggle")
    assert all(b.get_attribute("disabled") is not None for b in toggles)
    browser.shot(driver, "read-only")


WKT_CASES = {
    "<https://w3id.org/bimloc/crs/m/storey/1> POINT (1 2)": {"points": [[1, 2]], "lines": [], "polygons": []},
    "LINESTRING Z (0 0 1, 5 0 1)": {"points": [], "lines": [[[0, 0], [5, 0]]], "polygons": []},
    "MULTIPOINT ((0 0), (1 -1.5e0))": {"points": [[0, 0], [1, -1.5]], "lines": [], "polygons": []},
    "MULTILINESTRING ((0 0, 1 0), (2 2, 3 3, 4 2))": {
        "points": [],
        "lines": [[[0, 0], [1, 0]], [[2, 2], [3, 3], [4, 2]]],
        "polygons": [],
    },
    "POLYGON ((0 0, 4 0, 4 4, 0 0), (1 1, 2 1, 2 2, 1 1))": {
        "points": [],
        "lines": [],
        "polygons": [[[[0, 0], [4, 0], [4, 4], [0, 0]], [[1, 1], [2, 1], [2, 2], [1, 1]]]],
    },
    "MULTIPOLYGON (((0 0, 1 0, 1 1, 0 0)), ((5 5, 6 5, 6 6, 5 5)))": {
        "points": [],
        "lines": [],
        "polygons": [[[[0, 0], [1, 0], [1, 1], [0, 0]]], [[[5, 5], [6, 5], [6, 6], [5, 5]]]],
    },
    "GEOMETRYCOLLECTION (POINT (3 4), LINESTRING (0 0, 1 1))": {
        "points": [[3, 4]],
        "lines": [[[0, 0], [1, 1]]],
        "polygons": [],
    },
    "POLYGON EMPTY": {"points": [], "lines": [], "polygons": []},
}


def test_the_page_parses_every_wkt_type_the_map_uses(server: str, driver) -> None:
    browser.open_page(driver, server)
    got = driver.execute_async_script(
        """const [cases, done] = arguments;
        import('/web/wkt.js').then(m => done(Object.fromEntries(cases.map(c => {
          try { return [c, m.parseWkt(c)]; } catch (e) { return [c, String(e)]; } }))),
          e => done(String(e)));""",
        list(WKT_CASES),
    )
    assert got == WKT_CASES
    bad = driver.execute_async_script(
        """const done = arguments[0];
        import('/web/wkt.js').then(m => { try { m.parseWkt('CIRCLE (1 2)'); done('parsed'); }
          catch (e) { done(e.message); } });"""
    )
    assert "unsupported" in bad


def select_activity(driver, picker: str, iri: str) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    sel = Select(driver.find_element(By.ID, picker))
    values = [o.get_attribute("value") for o in sel.options]
    assert iri in values, f"{iri} not offered in the {picker} picker: {values}"
    sel.select_by_value(iri)


def test_run_overlay_time_slider_and_element_associations(server: str, prepared: Prepared, driver) -> None:
    from selenium.webdriver.common.by import By

    run = f"{ontology.BASE}run/{ontology.slug(prepared.run)}"
    pick_storey(driver, server)
    select_activity(driver, "run", run)
    plan = driver.find_element(By.ID, "plan")
    browser.wait(driver, lambda _d: plan.get_attribute("data-run-poses"), what="run drawn")
    [k] = sparql(
        server,
        f"SELECT (COUNT(DISTINCT ?i) AS ?n) WHERE {{ ?a a blc:Association ; prov:wasGeneratedBy {term(run)} ; blc:scanIndex ?i }}",
    )
    assert int(plan.get_attribute("data-run-poses")) == int(k["n"]) > 10

    # The slider picks a keyframe: its association lines are the ones the run recorded there.
    scans = sparql(
        server,
        f"""SELECT ?i (COUNT(?a) AS ?n) WHERE {{ ?a prov:wasGeneratedBy {term(run)} ; blc:scanIndex ?i ; blc:ofFeature ?f }}
        GROUP BY ?i ORDER BY ?i""",
    )
    middle = len(scans) // 2
    driver.execute_script(
        "const t = document.getElementById('time'); t.value = arguments[0]; t.dispatchEvent(new Event('input'));",
        middle,
    )
    assert int(plan.get_attribute("data-run-lines")) == int(scans[middle]["n"])
    assert f"scan {scans[middle]['i']})" in driver.find_element(By.ID, "time-label").text
    driver.find_element(By.ID, "all-assoc").click()
    assert int(plan.get_attribute("data-run-lines")) == sum(int(s["n"]) for s in scans[: middle + 1])

    # The element the robot used most: the panel says how often, and the store agrees.
    [top] = sparql(
        server,
        f"""SELECT ?el (COUNT(?a) AS ?n) WHERE {{ ?a prov:wasGeneratedBy {term(run)} ; blc:ofFeature ?f .
        ?f a blc:WallFaceFeature ; blc:represents ?el }} GROUP BY ?el ORDER BY DESC(?n) LIMIT 1""",
    )
    [total] = sparql(
        server,
        f"""SELECT (COUNT(?a) AS ?n) WHERE {{ ?f blc:represents {term(top["el"])} .
        ?a prov:wasGeneratedBy {term(run)} ; blc:ofFeature ?f }}""",
    )
    face = driver.find_element(By.CSS_SELECTOR, f'path.k-wall_face[data-el="{top["el"]}"]').get_attribute(
        "data-iri"
    )
    browser.click_feature(driver, face)
    browser.wait(
        driver,
        lambda d: f"associated {total['n']} times" in browser.text_of(d, "run-summary"),
        what=f"run summary saying {total['n']} associations",
    )
    browser.shot(driver, "run")


def test_comparison_colours_arrows_and_unmodelled(server: str, prepared: Prepared, driver) -> None:
    from selenium.webdriver.common.by import By

    cmp = f"{ontology.BASE}compare/{ontology.slug(prepared.comparison)}"
    pick_storey(driver, server)
    select_activity(driver, "comparison", cmp)
    plan = driver.find_element(By.ID, "plan")
    browser.wait(
        driver,
        lambda _d: plan.get_attribute("data-comparison") not in (None, "", "{}"),
        what="comparison drawn",
    )
    rows = sparql(
        server,
        f"""SELECT ?status (COUNT(?d) AS ?n) WHERE {{ ?d a blc:ElementDeviation ; prov:wasGeneratedBy {term(cmp)} ;
        blc:status ?status }} GROUP BY ?status""",
    )
    expected = {r["status"].removeprefix(ontology.BLC): int(r["n"]) for r in rows}
    assert json.loads(plan.get_attribute("data-comparison")) == expected
    for status in ("confirmed", "absent", "unobserved", "displaced"):
        drawn = driver.find_elements(By.CSS_SELECTOR, f"#plan-map path.st-{status}")
        assert bool(drawn) == bool(expected.get(status)), status
    assert len(driver.find_elements(By.CSS_SELECTOR, "#plan-cmp path.unmodelled")) == expected.get(
        "unmodelled", 0
    )
    if expected.get("displaced"):
        assert driver.find_elements(By.CSS_SELECTOR, "#plan-cmp path.arrow")
        displaced = driver.find_element(By.CSS_SELECTOR, "#plan-map path.st-displaced").get_attribute(
            "data-iri"
        )
        browser.click_feature(driver, displaced)
        browser.wait(
            driver,
            lambda d: browser.text_of(d, "el-status") == "displaced",
            what="comparison verdict in the panel",
        )
    browser.shot(driver, "comparison")


def test_pan_zoom_and_a_graph_query(server: str, driver) -> None:
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.actions.wheel_input import ScrollOrigin
    from selenium.webdriver.common.by import By

    pick_storey(driver, server)
    plan = driver.find_element(By.ID, "plan")
    root = driver.find_element(By.ID, "plan-root")
    scale = float(plan.get_attribute("data-scale"))
    driver.find_element(By.ID, "zoom-in").click()
    assert float(plan.get_attribute("data-scale")) == pytest.approx(scale * 1.25, rel=1e-3)
    ActionChains(driver).scroll_from_origin(ScrollOrigin.from_element(plan), 0, 300).perform()
    browser.wait(
        driver, lambda _d: float(plan.get_attribute("data-scale")) < scale * 1.25, what="wheel zoom out"
    )
    before = root.get_attribute("transform")
    ActionChains(driver).move_to_element(plan).click_and_hold().move_by_offset(80, 40).release().perform()
    after = root.get_attribute("transform")
    tx0, ty0 = (float(v) for v in before.strip("matrix()").split()[4:6])
    tx1, ty1 = (float(v) for v in after.strip("matrix()").split()[4:6])
    assert (tx1 - tx0, ty1 - ty0) == pytest.approx((80, 40), abs=2)
    assert driver.find_elements(By.CSS_SELECTOR, "#element .hint")  # a drag is not a click
    driver.find_element(By.ID, "fit").click()
    assert float(plan.get_attribute("data-scale")) == pytest.approx(scale, rel=1e-3)

    # CONSTRUCT comes back as Turtle, shown as text.
    box = run_in_box(driver, "CONSTRUCT { ?s a ?t } WHERE { ?s a <https://w3id.org/bot#Storey> ; a ?t }")
    assert box.get_attribute("data-state") == "done", box.text
    assert "Storey" in box.find_element(By.TAG_NAME, "pre").text
