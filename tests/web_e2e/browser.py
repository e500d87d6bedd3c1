"""Driving the page in Debian's headless chromium (selenium with the system chromedriver), and
running ``bimloc serve`` as a real process on a free local port."""

from __future__ import annotations

import contextlib
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"
BIMLOC = str(Path(sys.executable).with_name("bimloc"))
# Screenshots, kept after the run (out/ is git-ignored) for a person to look at.
ARTEFACTS = Path(__file__).resolve().parents[2] / "out" / "test-artefacts" / "web"


def require_browser() -> None:
    """Skip (with the reason) where the browser or its driver is not installed."""
    missing = [p for p in (CHROMIUM, CHROMEDRIVER) if not Path(p).exists()]
    if missing:
        pytest.skip(
            f"browser tests need Debian's chromium and chromium-driver ({', '.join(missing)} absent; "
            "`apt-get install chromium chromium-driver`, as .ci/run does)"
        )
    pytest.importorskip("selenium", reason="selenium is in the [test] extra")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bimloc(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """Run the CLI; fail the test with its stderr if it fails."""
    r = subprocess.run([BIMLOC, *args], capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0:
        pytest.fail(f"bimloc {' '.join(args)} exited {r.returncode}: {r.stderr.strip()[-2000:]}")
    return r


@contextlib.contextmanager
def serving(store: Path, token: str | None, log: Path) -> Iterator[str]:
    """``bimloc serve`` on 127.0.0.1 over ``store``; yields the base URL, stops it afterwards."""
    port = free_port()
    args = [BIMLOC, "serve", "--store", str(store), "--host", "127.0.0.1", "--port", str(port)]
    if token:
        args += ["--update-token", token]
    with log.open("w") as out:
        proc = subprocess.Popen(args, stdout=out, stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            if proc.poll() is not None:
                pytest.fail(f"bimloc serve exited {proc.returncode}: {log.read_text()[-2000:]}")
            try:
                if httpx.get(base + "/", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"bimloc serve did not answer in 60 s: {log.read_text()[-2000:]}")
            time.sleep(0.2)
        yield base
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def chrome(width: int = 1400, height: int = 1000):
    """A headless chromium session, with the page's console kept for the test's log."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        f"--window-size={width},{height}",
    ):
        opts.add_argument(a)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)


def wait(driver, cond, timeout: float = 20, what: str = "condition"):
    from selenium.common.exceptions import TimeoutException
    from selenium.webdriver.support.ui import WebDriverWait

    try:
        return WebDriverWait(driver, timeout).until(lambda d: cond(d))
    except TimeoutException:
        logs = "\n".join(e["message"] for e in driver.get_log("browser"))
        status = driver.execute_script("return document.getElementById('status')?.textContent")
        pytest.fail(f"timed out waiting for {what}; page status: {status!r}; console:\n{logs}")


def open_page(driver, base: str) -> None:
    driver.get(base + "/")
    wait(driver, lambda d: d.execute_script("return document.body.dataset.ready === '1'"), what="page ready")


def click_feature(driver, iri: str) -> None:
    """A real pointer click at the middle of a feature's drawn path (lines have no area, so
    selenium's element click refuses them)."""
    from selenium.webdriver.common.actions.action_builder import ActionBuilder
    from selenium.webdriver.common.by import By

    path = driver.find_element(By.CSS_SELECTOR, f'path.feat[data-iri="{iri}"]')
    x, y = driver.execute_script(
        """const p = arguments[0]; const q = p.getPointAtLength(p.getTotalLength() / 2);
        const s = new DOMPoint(q.x, q.y).matrixTransform(p.getScreenCTM()); return [s.x, s.y];""",
        path,
    )
    a = ActionBuilder(driver)
    a.pointer_action.move_to_location(round(x), round(y)).click()
    a.perform()


def console(driver) -> list[str]:
    return [e["message"] for e in driver.get_log("browser")]


def shot(driver, name: str) -> Path:
    ARTEFACTS.mkdir(parents=True, exist_ok=True)
    p = ARTEFACTS / f"{name}.png"
    driver.save_screenshot(str(p))
    print(f"screenshot: {p}")
    return p


def click_enabled(driver, element_id: str, timeout: float = 20) -> None:
    """Click a button once it is there and enabled; the panel re-renders after every answer,
    so a button found a moment ago may have been replaced: then find it again."""
    from selenium.common.exceptions import StaleElementReferenceException
    from selenium.webdriver.common.by import By

    def attempt(d) -> bool:
        try:
            found = d.find_elements(By.ID, element_id)
            if not found or not found[0].is_enabled():
                return False
            found[0].click()
            return True
        except StaleElementReferenceException:
            return False

    wait(driver, attempt, timeout, what=f"#{element_id} enabled")


def text_of(driver, element_id: str) -> str:
    """The element's text now, or "" while it is absent or being replaced."""
    from selenium.common.exceptions import StaleElementReferenceException
    from selenium.webdriver.common.by import By

    try:
        found = driver.find_elements(By.ID, element_id)
        return found[0].text if found else ""
    except StaleElementReferenceException:
        return ""
