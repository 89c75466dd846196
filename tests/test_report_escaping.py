"""Hostile names in a report (issue 14): no name ends the inspector's data early or runs, the
pages allow only their own scripts (CSP hashes, no 'unsafe-inline'), and object ids past 127 are
not clipped in the inspector."""

import os
import re

import numpy as np
import pytest

import idm
from harness import runner
from harness.report import build_report
from harness.report.html import content_security_policy, json_for_script, page, script_hash

HOSTILE = '<!--<script>x</script><script>document.title="pwned"</script>&amp;'
CHROMIUM = "/usr/bin/chromium"


def many_objects_scene(n=262):
    """n spheres; all but the last sit behind the camera, the last (id n - 1) fills the view."""
    objs = [{"surface": "sphere", "radius": 0.1, "translate": [0.0, 10.0 + k, 0.0], "name": f"hidden-{k}"}
            for k in range(n - 1)]
    objs.append({"surface": "sphere", "radius": 1.0, "name": HOSTILE,
                 "displacement": {"texture": "noise", "params": {"size": [16, 8], "seed": 3}, "scale": 0.1}})
    return idm.load_scene({"name": HOSTILE, "camera": {"eye": [0.0, -4.0, 0.0], "look_at": [0.0, 0.0, 0.0],
                                                        "up": [0.0, 0.0, 1.0], "resolution": [20, 20]},
                           "objects": objs, "lights": [{"kind": "point", "position": [2.0, -3.0, 2.0]}]})


@pytest.fixture(scope="module")
def hostile_report(tmp_path_factory):
    scene = many_objects_scene()
    # the reference is IDM's own frame here: this test is about the page, not the engines (and a
    # mesh of 262 objects would take longer than the point needs)
    engines = {"reference": lambda s, **kw: idm.render(s)}
    result = runner.run_scene(scene, engines=engines, bump=False)
    out = tmp_path_factory.mktemp("hostile") / "report"
    build_report(out, [result], title=HOSTILE, command="pytest", annotated=False)
    return out, result


def test_json_for_script_escapes_every_tag_opener():
    text = json_for_script({"name": HOSTILE})
    assert "<" not in text and ">" not in text and "&" not in text
    import json

    assert json.loads(text)["name"] == HOSTILE


def test_page_csp_allows_only_its_scripts_by_hash():
    html = page("t", "<p>x</p>", scripts=["var a = 1;"])
    csp = re.search(r'Content-Security-Policy" content="([^"]*)"', html).group(1)
    assert "unsafe-inline" not in csp.split("script-src")[1].split(";")[0]
    assert script_hash("\nvar a = 1;\n") in csp
    assert content_security_policy(()).count("script-src 'none'") == 1
    with pytest.raises(ValueError):
        page("t", "", scripts=["var s = '</script>';"])


def test_report_pages_hold_hostile_names_inertly(hostile_report):
    out, result = hostile_report
    for p in out.glob("*.html"):
        text = p.read_text()
        assert "<!--<script>" not in text, p.name
        assert '<script>document.title="pwned"' not in text, p.name
        assert "'unsafe-inline'; connect" not in text and "script-src 'unsafe-inline'" not in text


def test_inspector_keeps_object_ids_past_127(hostile_report):
    from harness.report.inspector import pack

    out, result = hostile_report
    assert int(result.frames["idm"].object_id.max()) == 261
    manifest, _ = pack(result, [])
    ids = next(a for a in manifest["arrays"] if a["name"] == "idm.object_id")
    assert ids["dtype"] == "int16"


@pytest.mark.skipif(not os.path.exists(CHROMIUM), reason=f"{CHROMIUM} is missing")
def test_browser_inspector_shows_object_261_by_name(hostile_report):
    sync_api = pytest.importorskip("playwright.sync_api")
    out, result = hostile_report
    W, H = result.scene.camera.resolution
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"])
        try:
            pg = b.new_page(viewport={"width": 1400, "height": 1000})
            errors = []
            pg.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            pg.on("pageerror", lambda e: errors.append(str(e)))
            pg.goto((out / f"{result.slug}.html").resolve().as_uri())
            pg.wait_for_selector("#inspector[data-ready='1']", timeout=15000)
            assert pg.title() != "pwned"
            box = pg.locator(".pix img").first.bounding_box()
            pg.mouse.move(box["x"] + (W / 2 + 0.5) * box["width"] / W, box["y"] + (H / 2 + 0.5) * box["height"] / H)
            pg.wait_for_function("document.querySelector('#inspector .ins-xy').textContent !== '—'", timeout=5000)
            text = pg.locator("#inspector").inner_text()
            row = next(line for line in text.splitlines() if line.startswith("object\t"))
            assert row.split("\t")[1] == HOSTILE, row
            assert not errors, errors
        finally:
            b.close()


def test_inspector_keeps_values_past_float32_range():
    from harness.report.inspector import _compact

    assert _compact(np.array([1.0, np.nan, np.inf])).dtype == np.float32
    big = _compact(np.array([3e99, np.nan]))
    assert big.dtype == np.float64 and big[0] == 3e99          # not inf in the inspector
