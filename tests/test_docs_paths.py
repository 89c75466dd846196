"""The docs name only what exists: every repository path named in README.md and
docs/*.md is a file or folder of the repository (and every ``file.py::name`` a name
defined in that file), every ``python -m`` module of the project can be run, the docs
keep no work log, and docs/paper-method.md's list of the paper method's choices is the
one ``idm.search.paper`` documents and the kernel marks."""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
PACKAGES = ("idm", "harness", "reference_mesh", "tests")   # the project's own top-level packages

# A backticked span that is one token of path characters, optionally followed by
# ``::name`` (a test or function in that file).
_PATH_TOKEN = re.compile(r"^(?P<path>[A-Za-z0-9_.\-/<>*…]+?)(?:::(?P<name>[A-Za-z_][A-Za-z0-9_.]*))?$")
_EXTENSIONS = (".py", ".md", ".toml", ".json", ".html", ".js", ".css")
_PLACEHOLDER = re.compile(r"[<>*…]")

# Paths the docs name that are not files of the repository, each with its reason.
NOT_REPOSITORY_PATHS = {
    "ci-cylinder.toml": "docs/scenes.md asks the reader to save its example under this name",
    "metrics.json": "a file of every run report (reports/<scene>/metrics.json), written by `run`",
    "sweep/points.csv": "written by `idm-harness sweep` into its report folder",
    "points.json": "written by `idm-harness sweep` into its report folder",
    "summary.json": "written by `gate` and `sweep` into their report folders",
    "embreex/.dylibs": "the embreex wheel's library folder on macOS, not this repository's",
    "cycles_convergence.md": "written by `python -m harness.measure.cycles_convergence --out`",
    ".json": "the extension of the file `cycles_convergence --out` writes beside it",
}
# EXR channel groups such as `position.X/Y/Z` or `uv.U/V` (docs/engines.md) are not paths.
_CHANNELS = re.compile(r"^[A-Za-z_]+\.[A-Z](/[A-Z])+$")
# Output folders the commands create (reports/README.md says what each holds); every path
# under them is a command's output.  Only reports/README.md itself is committed.
GENERATED_PREFIXES = {
    "reports/default/": "`idm-harness run` on the default scene",
    "reports/run/": "`idm-harness run` on several scenes",
    "reports/gate-": "`idm-harness gate SUITE` (reports/gate-<suite>/)",
    "reports/sweep/": "`idm-harness sweep`",
    "reports/stress/": "`idm-harness stress`",
    "reports/trace/": "`idm-harness trace`",
    "reports/figures/": "`idm-harness figures`",
}


def _prose(text):
    """The text outside fenced code blocks (those are examples, checked by
    tests/test_docs_examples.py, and may name the files they create)."""
    return re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)


def _blocks(text):
    """The prose cut into blocks that share a context: paragraphs, list items and table rows."""
    blocks, cur = [], []
    for line in _prose(text).splitlines():
        starts = re.match(r"\s*([*-] |\d+\. |\|)", line) or not line.strip()
        if starts and cur:
            blocks.append("\n".join(cur))
            cur = []
        if line.strip():
            cur.append(line)
    if cur:
        blocks.append("\n".join(cur))
    return blocks


def _top_level():
    return {p.name for p in ROOT.iterdir() if not p.name.startswith((".git", ".pytest", ".bench"))}


def named_paths(doc):
    """(path, name, as written) for every backticked token of ``doc`` that looks like a repository path:
    it contains a ``/`` or ends in one of the project's file extensions; ``name`` is the
    part after ``::`` or None.

    A path whose first part is not an entry of the repository's root (``scene.py``,
    ``commands/``) is read the way the prose means it: inside the folder last named in
    the same paragraph, list item or table row by a path from the root or a package name
    (``idm/`` ... ``scene.py`` is ``idm/scene.py``); with none named, from the root."""
    top = _top_level()
    out = []
    for block in _blocks(doc.read_text(encoding="utf-8")):
        context = ""
        for a, b in re.findall(r"``(.+?)``|`([^`\n]+)`", block):
            span = (a or b).strip()
            if span in PACKAGES:
                context = span + "/"
                continue
            m = _PATH_TOKEN.match(span)
            if not m:
                continue
            path = m["path"]
            if not re.search(r"[A-Za-z]", path) or path.startswith(("/", "http", "-")):
                continue                               # a formula such as 1/2, an option, a system path
            if not ("/" in path or path.endswith(_EXTENSIONS)) or _CHANNELS.match(path):
                continue
            if path.split("/")[0] in top:
                context = path if path.endswith("/") else path.rpartition("/")[0] + "/"
                if path.rpartition("/")[0] == "":
                    context = ""
            else:
                path = context + path
            out.append((path, m["name"], m["path"]))
    return out


def named_modules(doc):
    """Every ``python -m X.Y`` of the project's packages named in ``doc``, code blocks included."""
    mods = re.findall(r"python -m ([A-Za-z_][A-Za-z0-9_.]*)", doc.read_text(encoding="utf-8"))
    return [m for m in mods if m.split(".")[0] in PACKAGES]


def named_links(doc):
    """Targets of markdown links that point at files (not anchors or addresses)."""
    links = re.findall(r"\]\(([^)\s]+)\)", _prose(doc.read_text(encoding="utf-8")))
    return [t.split("#")[0] for t in links if not t.startswith(("#", "http://", "https://", "mailto:"))
            and len(t) > 1]


def _found(doc, path, written):
    """The file or folder a named path means, from the repository's root, or (as a markdown
    link would be read) as written, from the doc's own folder; None if neither exists."""
    for candidate in (ROOT / path.rstrip("/"), doc.parent / written.rstrip("/")):
        if candidate.exists():
            return candidate
    return None


def _skipped(path, written):
    return (_PLACEHOLDER.search(path) is not None or written in NOT_REPOSITORY_PATHS
            or path.startswith(tuple(GENERATED_PREFIXES)))


def _missing(doc):
    missing = []
    for path, name, written in named_paths(doc):
        if _skipped(path, written):
            continue
        found = _found(doc, path, written)
        if found is None:
            missing.append(path)
        elif name and found.suffix == ".py":
            source = found.read_text(encoding="utf-8")
            top = re.escape(name.split(".")[0])
            if not re.search(rf"^\s*(def|class)\s+{top}\b|^{top}\s*[:=]", source, re.M):
                missing.append(f"{path}::{name}")
    for mod in named_modules(doc):
        rel = mod.replace(".", "/")
        if not ((ROOT / f"{rel}.py").is_file() or (ROOT / rel / "__init__.py").is_file()):
            missing.append(f"python -m {mod}")
    for link in named_links(doc):
        if not (doc.parent / link).exists():
            missing.append(f"link {link}")
    return missing


def test_the_path_extraction_sees_paths_and_skips_formulas(tmp_path):
    doc = tmp_path / "x.md"
    doc.write_text("`idm/hits.py`, `a.py::f`, `1 / L`, `(X x d)_z / (2 pi rho^2)`, `1/2`, `--x/-y`,\n"
                   "`reports/<scene>/`, `/proc/self/smaps`, `idm-harness run`, `uv.U/V`, `image.R/G/B`\n"
                   "```sh\ncat not/a/named/path.py\n```\n"
                   "* `harness/` holds `cli.py` and `commands/`\n"
                   "* `textures.py` of `idm` is `idm/texture/textures.py`, not `textures.py`\n"
                   "| `reference_mesh` | `trace.py` |\n", encoding="utf-8")
    assert [(p, n) for p, n, _ in named_paths(doc)] == [("idm/hits.py", None), ("idm/a.py", "f"), ("reports/<scene>/", None),
                                ("harness/", None), ("harness/cli.py", None), ("harness/commands/", None),
                                ("textures.py", None), ("idm/texture/textures.py", None),
                                ("idm/texture/textures.py", None), ("reference_mesh/trace.py", None)]


@pytest.mark.parametrize("doc", DOCS, ids=[d.name for d in DOCS])
def test_every_path_the_docs_name_exists(doc):
    assert named_paths(doc) or named_modules(doc) or doc.name == "scenes.md"
    assert _missing(doc) == [], f"{doc.relative_to(ROOT)} names paths that do not exist"


# "session" (a work session), "issue N" and "helper" (a person) would be a work log or
# cite the project's tracker.  One ordinary technical use is allowed: design.md's
# "Helpers:" introducing the helper methods of Hits (Hits.empty, take, rows).
_LOG_WORDS = re.compile(r"\bsession\b|\bissue \d+|\bhelper", re.I)
_ALLOWED = {("design.md", "Helpers: `Hits.empty(n)`")}


@pytest.mark.parametrize("doc", DOCS, ids=[d.name for d in DOCS])
def test_the_docs_keep_no_work_log(doc):
    hits = []
    for line in doc.read_text(encoding="utf-8").splitlines():
        if _LOG_WORDS.search(line) and not any(doc.name == d and s in line for d, s in _ALLOWED):
            hits.append(line.strip()[:100])
    assert hits == []


def _paper_choices():
    """The titles of the numbered choices in idm.search.paper's module docstring."""
    doc = ast.get_docstring(ast.parse((ROOT / "idm/search/paper.py").read_text(encoding="utf-8")))
    return re.findall(r"^\s*(\d+)\. \*([^*]+?)\.?\*", doc, re.M)


def test_paper_method_md_lists_the_choices_of_idm_search_paper():
    choices = _paper_choices()
    assert [int(n) for n, _ in choices] == list(range(1, len(choices) + 1))
    text = (ROOT / "docs/paper-method.md").read_text(encoding="utf-8")
    listed = re.findall(r"^(\d+)\. \*\*([^*]+?)\*\*", text, re.M)
    assert [(int(n), t.rstrip(".")) for n, t in listed] == [(int(n), t) for n, t in choices]


def test_every_choice_is_marked_in_the_paper_kernel():
    """Each of the choices is marked ``CHOICE: (n)`` (or ``CHOICE n:``, or an unnumbered
    ``CHOICE:``) where the kernel makes it; the docstring's own mention of the marker (in double backticks) is not a marker.
    Numbered markers must name every choice (one choice may be marked at several places);
    unnumbered ones must be one per choice."""
    source = (ROOT / "idm/search/_kernels_paper.py").read_text(encoding="utf-8")
    markers = [a or b for a, b in
               re.findall(r"(?<!``)\bCHOICE(?:\s*[#(]?(\d+)\)?)?:(?:\s*\((\d+)\))?", source)]
    n = len(_paper_choices())
    numbered = {int(k) for k in markers if k}
    if numbered:
        assert numbered == set(range(1, n + 1)), "numbered CHOICE markers do not cover the choices"
    else:
        assert len(markers) == n, f"{len(markers)} CHOICE: markers in the kernel for {n} choices"
