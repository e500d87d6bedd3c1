"""The browser view on a real model (Office_A: 487 walls, ~2,700 features): how long the first
draw of a storey takes in the browser (logged, not asserted) and the IFC2X3 property sets of a
clicked wall read from its ifcOWL graph."""

from __future__ import annotations

import pytest
from conftest import shared
from web_e2e import browser

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def office(tmp_path_factory: pytest.TempPathFactory):
    browser.require_browser()
    ifc = shared("ifc/Office_A_20110811.ifc")
    tmp = tmp_path_factory.mktemp("web-office")
    browser.bimloc("ingest", str(ifc), "--store", str(tmp / "store"), timeout=600)
    with browser.serving(tmp / "store", None, tmp / "serve.log") as base:
        yield base


def test_office_first_draw_and_property_sets(office: str) -> None:
    from selenium.webdriver.common.by import By

    d = browser.chrome()
    try:
        browser.open_page(d, office)
        plan = d.find_element(By.ID, "plan")
        browser.wait(d, lambda _d: int(plan.get_attribute("data-features") or 0) > 0, what="plan drawn")
        n = int(plan.get_attribute("data-features"))
        print(
            f"Office_A first draw: {n} features in {plan.get_attribute('data-first-draw-ms')} ms "
            f"(of which query {plan.get_attribute('data-query-ms')} ms)"
        )
        assert n > 1000  # the storey's map really was drawn, not a sample of it
        face = d.find_elements(By.CSS_SELECTOR, "path.k-wall_face:not(.off)")[0].get_attribute("data-iri")
        browser.click_feature(d, face)
        browser.wait(d, lambda _d: _d.find_elements(By.CSS_SELECTOR, "#psets tr td"), what="property sets")
        text = d.find_element(By.ID, "psets").text
        assert "Pset_WallCommon" in text and "IsExternal" in text
        browser.shot(d, "office-a")
        print("\n".join(m for m in browser.console(d) if "first draw" in m))
    finally:
        d.quit()
