"""The docs cannot rot: every TOML example in README.md and docs/*.md loads (scenes with
``idm.load_scene``, suites with the gate's loader), the README's Python runs, and the
key tables of docs/scenes.md list every key the loader accepts, with its defaults."""

import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

import idm
from idm import scene as S
from idm.texture.reconstruction import INTERPOLATIONS
from idm.texture.textures import GENERATORS

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SCENES_MD = ROOT / "docs" / "scenes.md"


def _blocks(path, lang):
    return re.findall(rf"^```{lang}\n(.*?)^```", path.read_text(encoding="utf-8"), re.S | re.M)


TOML_EXAMPLES = [(p, i, text) for p in DOCS for i, text in enumerate(_blocks(p, "toml"))]


def test_the_docs_hold_the_examples_they_promise():
    assert len(_blocks(SCENES_MD, "toml")) >= 4          # CI scene, investigation, paper figure, image
    assert "docs/scenes.md" in (ROOT / "README.md").read_text(encoding="utf-8")


@pytest.mark.parametrize("path, i, text", TOML_EXAMPLES,
                         ids=[f"{p.name}-{i}" for p, i, _ in TOML_EXAMPLES])
def test_every_toml_example_loads(path, i, text, tmp_path):
    data = tomllib.loads(text)
    if "scenes" in data:                                  # a gate suite
        from harness.gate import load_suite

        suite = tmp_path / "suite.toml"
        suite.write_text(text, encoding="utf-8")
        assert load_suite(str(suite)).scenes
        return
    scene = idm.load_scene(data, base_dir=path.parent)    # image paths are relative to the doc's folder
    assert scene.objects and scene.camera.resolution[0] >= 1


def test_the_readme_python_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    blocks = _blocks(ROOT / "README.md", "python")
    assert blocks and any("harness.compare(" in b and ".metrics" in b for b in blocks)
    namespace = {}
    for b in blocks:
        exec(compile(b, "README.md", "exec"), namespace)    # noqa: S102 - the README's own snippets
    assert namespace["cmp"].metrics["coverage_mismatch"] >= 0.0
    assert list(tmp_path.iterdir()) == []                  # the snippets write nothing


def test_image_texture_convention_first_channel_normalised_row_0_bottom():
    scene = idm.load_scene(tomllib.loads(_blocks(SCENES_MD, "toml")[3]), base_dir=SCENES_MD.parent)
    A = scene.objects[0].texture.samples
    assert A.shape == (32, 64)
    # the white block is in the image's top-left corner: the last sample rows (v near 1), u near 0
    assert np.all(A[-4:, :8] == 1.0) and np.all(A[:4, :8] == 0.0)
    # 16-bit values divided by 65535: whole multiples of 1/65535, in [0, 1]
    assert np.allclose(A * 65535, np.round(A * 65535), atol=1e-6) and A.min() == 0.0 and A.max() == 1.0
    assert scene.objects[0].texture.heights.max() == pytest.approx(0.25)


def _documented_keys(section):
    """Keys in the first column of the tables under the heading ``## section``."""
    text = SCENES_MD.read_text(encoding="utf-8")
    body = text.split(f"\n## {section}\n", 1)[1].split("\n## ", 1)[0]
    rows = [r for r in body.splitlines() if r.startswith("| `")]
    return {r.split("`")[1]: [c.strip() for c in r.split("|")[1:-1]] for r in rows}


def _default(cell):
    """The documented default as a value, e.g. '`[0, 1, 0]`' -> [0, 1, 0] (None if not a literal)."""
    m = re.fullmatch(r"`([^`]+)`(?: .*)?", cell)
    if not m:
        return None
    try:
        return tomllib.loads(f"x = {m.group(1)}")["x"]
    except tomllib.TOMLDecodeError:
        return None


MINIMAL = {"camera": {"eye": [0, 0, 3], "look_at": [0, 0, 0]}, "objects": [{"surface": "sphere"}],
           "lights": [{"kind": "point", "position": [1, 1, 1]}]}


def test_every_loader_key_is_documented_with_its_default():
    raw = idm.load_scene(MINIMAL).raw
    tables = {
        "Top level": ({"name", "description", "camera", "objects", "lights", "render"}, None),
        "Camera": ({"eye", "look_at", "up", "fov_y_deg", "resolution"}, raw["camera"]),
        "Objects": (S._OBJECT_KEYS, raw["objects"][0]),
        "Displacement": (S._DISPLACEMENT_KEYS, raw["objects"][0]["displacement"]),
        "Lights": ({"kind", "position", "direction", "intensity"}, {"intensity": raw["lights"][0]["intensity"]}),
        "Render settings": ({"ambient", "background"}, raw["render"]),
    }
    for section, (keys, loaded) in tables.items():
        doc = _documented_keys(section)
        names = {k.strip("[]") for k in doc}
        assert {k for k in keys if k not in ("camera", "objects", "lights", "render", "displacement")} <= names, \
            section
        for key, cells in doc.items():
            if loaded is None or key not in loaded or len(cells) < 3:
                continue
            want, got = _default(cells[2]), loaded[key]
            if want is None or (isinstance(want, str) and "<" in want):
                continue                                  # not a literal ("the file's stem", "<surface>-<index>")
            if isinstance(want, (str, dict)):
                assert want == got, (section, key)
            else:
                assert np.allclose(np.asarray(want, float), np.asarray(got, float)), (section, key)


def test_every_surface_key_and_default_is_documented():
    text = SCENES_MD.read_text(encoding="utf-8").split("\n## Surfaces\n", 1)[1].split("\n## ", 1)[0]
    for surface, keys in S._SURFACE_KEYS.items():
        row = next(r for r in text.splitlines() if r.startswith(f"| `{surface}` |"))
        params = idm.load_scene({**MINIMAL, "objects": [{"surface": surface}]}).objects[0].surface.params()
        for k in keys:
            m = re.search(rf"`{k}` \((\[[^\]]*\]|[^,)]+)", row)      # "(1.0, > 0)" or "([2.0, 2.0], ...)"
            assert m, (surface, k)
            want = tomllib.loads(f"x = {m.group(1)}")["x"]
            assert np.allclose(np.asarray(want, float), np.asarray(params[k], float)), (surface, k)


def test_every_generator_and_parameter_is_documented():
    text = SCENES_MD.read_text(encoding="utf-8").split("\n## Generators\n", 1)[1].split("\n## ", 1)[0]
    rows = {r.split("`")[1]: r for r in text.splitlines() if r.startswith("| `")}
    assert set(rows) == set(GENERATORS)
    for name, (_, allowed) in GENERATORS.items():
        for p in allowed:
            assert f"`{p}`" in rows[name] or (name == "cube-int" and p in ("size", "half_size", "radius")), (name, p)
    assert all(f"`{m}`" in SCENES_MD.read_text(encoding="utf-8") for m in INTERPOLATIONS)


def test_no_reference_to_outside_contracts():
    """Code and docs cite docs/design.md and docs/scenes.md, never a file outside the repository."""
    # the outside contract's name, spelled so that this file does not itself match
    outside = "DESI" + "GN"
    bad = re.compile(outside + r" §|" + outside + r"\.md|\.\./" + "shared")
    for path in [*DOCS, *ROOT.glob("idm/**/*.py"), *ROOT.glob("harness/**/*.py"), *ROOT.glob("reference_mesh/**/*.py")]:
        assert not bad.search(path.read_text(encoding="utf-8")), path


@pytest.mark.parametrize("doc", ["scenes.md", "design.md"])
def test_the_docs_python_snippets_run_on_their_own(doc, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    blocks = _blocks(ROOT / "docs" / doc, "python")
    assert blocks
    for b in blocks:
        exec(compile(b, doc, "exec"), {})                   # noqa: S102 - each block alone, nothing defined before
    assert list(tmp_path.iterdir()) == []


def test_docs_suites_md_lists_every_suite_key():
    from harness.gate import suite as GS

    text = (ROOT / "docs" / "suites.md").read_text(encoding="utf-8")
    rows = set(re.findall(r"^\| `([a-z_]+)` \|", text, re.M))
    assert GS._SUITE_KEYS | GS._SCENE_KEYS <= rows, sorted((GS._SUITE_KEYS | GS._SCENE_KEYS) - rows)
