"""What a person sees: the report and the docs' front page opened in headless Chromium.

A page fails when the browser logs a console error, an image does not load (a zero natural
width), or the page shows (almost) no text. Each page's screenshot is saved under
``$GAILJAX_SCREENSHOT_DIR`` (default: the test's tmp folder) for a person to look at.

Needs Debian's ``chromium`` and ``chromium-driver`` (``.ci/run`` installs them where it can) and
``selenium`` (the test extra); without them the tests skip, saying what is missing. The docs'
page needs the built site (``.ci/run`` builds it before the tests:
``python -m sphinx -b html docs docs/_build/html``).
"""

import os
import shutil
from pathlib import Path

import pytest

import gailjax as gj
from gailjax.report import write_report

ROOT = Path(__file__).resolve().parents[1]
DOCS_INDEX = ROOT / "docs" / "_build" / "html" / "index.html"
LAPTOP = (1280, 800)


def _browser():
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed")
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver_path = shutil.which("chromedriver")
    if not chromium or not driver_path:
        pytest.skip("headless Chromium needs Debian's chromium and chromium-driver packages")
    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        options.add_argument(flag)
    options.add_argument(f"--window-size={LAPTOP[0]},{LAPTOP[1]}")
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    service = webdriver.ChromeService(executable_path=driver_path)
    return webdriver.Chrome(options=options, service=service)


@pytest.fixture(scope="module")
def browser():
    driver = _browser()
    yield driver
    driver.quit()


def _screenshot_dir(tmp_path) -> Path:
    folder = Path(os.environ.get("GAILJAX_SCREENSHOT_DIR", tmp_path))
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def look_at(browser, page: Path, shot: Path) -> dict:
    """Open ``page``; its console errors, broken images, visible text and overflow."""
    browser.get(page.resolve().as_uri())  # returns once the page has loaded
    found = browser.execute_script(
        """
        const imgs = Array.from(document.images);
        return {
          broken: imgs.filter(i => !i.complete || i.naturalWidth === 0).map(i => i.src.slice(0, 80)),
          images: imgs.length,
          text: document.body ? document.body.innerText.length : 0,
          wide: document.documentElement.scrollWidth > window.innerWidth + 1,
        };
        """
    )
    errors = [e for e in browser.get_log("browser") if e.get("level") == "SEVERE"]
    # a full-page screenshot: the window grown to the page's height
    height = browser.execute_script("return document.documentElement.scrollHeight")
    browser.set_window_size(LAPTOP[0], min(max(height, LAPTOP[1]), 12000))
    browser.save_screenshot(str(shot))
    browser.set_window_size(*LAPTOP)
    return {**found, "errors": errors}


def test_the_report_opens_without_errors_at_a_laptops_width(browser, tmp_path):
    env, expert = gj.make("MountainCar-v0"), gj.zoo_expert("MountainCar-v0")
    extraction = gj.behavioural_cloning(env, expert, depth=2, n_expert_episodes=2, seed=7)
    page = write_report(extraction, env, expert, tmp_path / "report", n_episodes=5)
    seen = look_at(browser, page, _screenshot_dir(tmp_path) / "report.png")
    assert seen["errors"] == []
    assert seen["images"] == 3 and seen["broken"] == []
    assert seen["text"] > 500
    assert not seen["wide"], "the report scrolls sideways at a laptop's width"


def test_the_docs_front_page_opens_without_errors(browser, tmp_path):
    if not DOCS_INDEX.exists():
        pytest.skip(f"the docs are not built ({DOCS_INDEX} is missing; .ci/run builds them)")
    seen = look_at(browser, DOCS_INDEX, _screenshot_dir(tmp_path) / "docs_index.png")
    assert seen["errors"] == []
    assert seen["broken"] == []
    assert seen["text"] > 500
    assert not seen["wide"]


def test_a_missing_image_is_seen(browser, tmp_path):
    """The check itself: a page with a missing image and a script error fails both checks."""
    page = tmp_path / "broken.html"
    page.write_text(
        "<!DOCTYPE html><html><body><p>text</p><img src='nowhere.png'>"
        "<script>undefined_function()</script></body></html>"
    )
    seen = look_at(browser, page, tmp_path / "broken.png")
    assert seen["broken"] and seen["errors"]
