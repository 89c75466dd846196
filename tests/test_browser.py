"""Open a generated report in a real browser (Debian chromium via Playwright):
every image loads, no console errors, no request leaves the report folder, and
hovering a pixel shows its values in the inspector."""

import os

import pytest

from harness_support import session_report

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
        "--disable-sync", "--no-first-run"]

pytestmark = pytest.mark.skipif(not os.path.exists(CHROMIUM),
                                reason=f"{CHROMIUM} is missing (.ci/run installs Debian's chromium)")


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def report():
    return session_report()


def _open(browser, url, root):
    """A page whose every request is checked: only file:// under ``root``, data: and blob:."""
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    log = {"console": [], "outside": [], "requests": [], "failed": []}
    page.on("console", lambda m: log["console"].append(m.text) if m.type in ("error", "warning") else None)
    page.on("pageerror", lambda e: log["console"].append(f"page error: {e}"))
    page.on("requestfailed", lambda r: log["failed"].append(r.url))
    prefix = root.resolve().as_uri() + "/"

    def route(r):
        u = r.request.url
        log["requests"].append(u)
        if u.startswith(prefix) or u.startswith(("data:", "blob:")):
            r.continue_()
        else:
            log["outside"].append(u)
            r.abort()

    page.route("**/*", route)
    page.goto(url)
    page.wait_for_load_state("load")
    return page, log


def _check_images(page):
    imgs = page.evaluate("Array.from(document.images).map(i => [i.getAttribute('src'), i.complete, i.naturalWidth])")
    assert imgs, "no images on the page"
    broken = [src for src, complete, w in imgs if not complete or w == 0]
    assert not broken, f"images that did not load: {broken}"
    return imgs


def test_browser_index_loads_cleanly(browser, report):
    out, _ = report
    page, log = _open(browser, (out / "index.html").resolve().as_uri(), out)
    _check_images(page)
    assert not log["outside"], log["outside"]
    assert not log["console"], log["console"]
    assert not log["failed"], log["failed"]
    page.close()


def test_browser_scene_page_loads_and_inspector_shows_pixel_values(browser, report):
    out, results = report
    r = results[0]
    page, log = _open(browser, (out / f"{r.slug}.html").resolve().as_uri(), out)
    imgs = _check_images(page)
    assert len(imgs) >= 10                              # previews, heatmaps, coverage, shadows, flags
    page.wait_for_selector("#inspector[data-ready='1']", timeout=15000)
    img = page.locator(".pix img").first
    box = img.bounding_box()
    W, H = r.scene.camera.resolution
    # aim at the centre of a pixel that both engines hit
    both = r.comparison.masks["both_hit"]
    ys, xs = both.nonzero()
    x, y = int(xs[len(xs) // 2]), int(ys[len(ys) // 2])
    page.mouse.move(box["x"] + (x + 0.5) * box["width"] / W, box["y"] + (y + 0.5) * box["height"] / H)
    page.wait_for_function(f"document.querySelector('#inspector .ins-xy').textContent === '({x}, {y})'",
                           timeout=5000)
    text = page.locator("#inspector").inner_text()
    rows = {line.split("\t")[0]: line.split("\t")[1:] for line in text.splitlines() if "\t" in line}
    assert rows["hit"][:2] == ["yes", "yes"], text
    for col, e in enumerate(("idm", "reference")):
        assert float(rows["t"][col]) == pytest.approx(r.frames[e].t[y, x], rel=1e-6), text
        u, v = (float(q) for q in rows["u, v"][col].split(","))
        assert (u, v) == pytest.approx(tuple(r.frames[e].uv[y, x]), abs=1e-6), text
    if "bump" in r.frames and r.frames["bump"].hit[y, x]:          # bump mapping's (u, v) too, not "—"
        u, v = (float(q) for q in rows["u, v"][2].split(","))
        assert (u, v) == pytest.approx(tuple(r.frames["bump"].uv[y, x]), abs=1e-6), text
        assert "sRGB" in rows["bump image error"][0], text
    assert "position error" in text and "flags" in text and "IDM vs reference" in text
    # clicking pins the pixel: moving away does not change it
    page.mouse.click(box["x"] + (x + 0.5) * box["width"] / W, box["y"] + (y + 0.5) * box["height"] / H)
    page.mouse.move(box["x"] + 1, box["y"] + 1)
    assert page.locator("#inspector .ins-xy").inner_text() == f"({x}, {y})"
    # a worst-pixel link pins its pixel
    link = page.locator("a.px").first
    lx, ly = link.get_attribute("data-x"), link.get_attribute("data-y")
    link.click()
    assert page.locator("#inspector .ins-xy").inner_text() == f"({lx}, {ly})"
    assert not log["outside"], log["outside"]
    assert not log["console"], log["console"]
    assert not log["failed"], log["failed"]
    assert all(u.startswith("file://") for u in log["requests"])
    page.close()


def test_browser_stress_page_fits_a_1440_px_window(browser, tmp_path):
    """The per-case table (both methods) fits the width; each case's description has a full-width row."""
    from harness.cli import main

    out = tmp_path / "stress"
    assert main(["stress", "--quick", "--case", "sphere-equator-tangent", "--case", "sphere-inside-shell",
                 "--out", str(out), "-q"]) in (0, 1)
    page = browser.new_page(viewport={"width": 1440, "height": 900})
    page.goto((out / "stress.html").resolve().as_uri())
    page.wait_for_load_state("load")
    assert page.evaluate("document.documentElement.scrollWidth") <= 1440
    widths = page.evaluate("Array.from(document.querySelectorAll('table.stress tr.desc td'))"
                           ".map(td => td.getBoundingClientRect().width)")
    assert len(widths) == 2 and min(widths) > 1000                   # readable, not squeezed into a column
    page.close()


def test_browser_trace_page_shows_the_truth_the_picture_and_every_event(browser, tmp_path):
    import json

    from harness.cli import main

    out = tmp_path / "tr"
    assert main(["trace", "fig6-spikes", "--pixel", "128", "100", "--resolution", "256x256", "--out", str(out),
                 "-q"]) == 0
    doc = json.loads((out / "trace.json").read_text())
    page, log = _open(browser, (out / "index.html").resolve().as_uri(), out)
    _check_images(page)
    text = page.inner_text("body")
    assert "brute-force oracle" in text and "reference mesh (certified, refined)" in text
    assert f"{doc['truth']['oracle']['t']:.12g}" in text and f"{doc['result']['t']:.12g}" in text
    rows = page.evaluate("document.querySelector('table.trace-events').rows.length")
    assert rows == len(doc["objects"][0]["events"]) + 1                 # a header and one row per event
    assert page.evaluate("document.querySelector('figure a').getAttribute('href')") == "trace-object0.png"
    assert page.evaluate("document.documentElement.scrollWidth") <= 1400      # the picture fits the window
    assert not log["console"] and not log["outside"] and not log["failed"], log
    page.close()
