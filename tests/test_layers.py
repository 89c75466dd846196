"""The layers of the project: the scene model imports no engine, the ground truth borrows nothing
of the engine under test, the report stage renders nothing, and no package imports in a circle."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from harness import code_version as cv

ROOT = cv.ROOT
IDM_ENGINE = ("idm.search",)
"""The IDM engine's modules (its search methods, their kernels, its driver and its render kernels)."""

MODEL = ["idm", "idm.scene", "idm.toml_input", "idm.limits", "idm.tolerances", "idm.hits", "idm.shading",
         "idm.engine", "idm.surfaces", "idm.surfaces._kernels", "idm.texture", "idm.texture._kernels",
         "idm.texture.reconstruction", "idm.texture.textures", "idm._kernels_frame", "idm._kernels_transform",
         "idm._kernels_model", "idm._numba_config"]


def _imports(path):
    """(module, names) of every import in a file, anywhere in it, absolute (relative ones resolved)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return [i for node in ast.walk(tree) if isinstance(node, (ast.Import, ast.ImportFrom))
            for i in _imports_of(node, path)]


def _files(*folders):
    return [f for d in folders for f in sorted((ROOT / d).rglob("*.py")) if "__pycache__" not in f.parts]


def _in_engine(module):
    return any(module == m or module.startswith(m + ".") for m in IDM_ENGINE)


def test_importing_the_model_does_not_import_the_engine():
    code = ("import sys\n" + "".join(f"import {m}\n" for m in MODEL)
            + "idm.load_scene('default')\n"
            + "bad = sorted(m for m in sys.modules if m == 'idm.search' or m.startswith('idm.search.'))\n"
            + "print(','.join(bad))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"the model imported the engine: {out.stdout.strip()}"


def test_the_model_and_the_ground_truth_import_nothing_of_the_idm_engine():
    model_files = [f for f in _files("idm") if "search" not in f.relative_to(ROOT).parts]
    truth_files = _files("reference_mesh") + [ROOT / "harness" / "brute_force.py"]
    bad = []
    for f in model_files + truth_files:
        for module, names in _imports(f):
            if _in_engine(module) or any(_in_engine(f"{module}.{n}") for n in names):
                bad.append(f"{f.relative_to(ROOT)}: {module} {names}")
    # idm/__init__.py loads the engine's public front lazily (PEP 562 __getattr__), on first use only
    bad = [b for b in bad if not b.startswith("idm/__init__.py: idm.search ['render']")]
    assert not bad, "\n".join(bad)


def test_the_ground_truth_imports_no_private_name_of_idm():
    bad = []
    for f in _files("reference_mesh") + [ROOT / "harness" / "brute_force.py"]:
        for module, names in _imports(f):
            if module.split(".")[0] != "idm":
                continue
            private = [n for n in names if n.startswith("_") and not (
                n in _PUBLIC_KERNEL_MODULES and cv._module_file(f"{module}.{n}", ROOT) is not None)]
            if private or (module.split(".")[-1].startswith("_") and module.split(".")[-1] != "__init__"
                           and module.split(".")[-1] not in _PUBLIC_KERNEL_MODULES):
                bad.append(f"{f.relative_to(ROOT)}: from {module} import {', '.join(names)}")
    assert not bad, "\n".join(bad)


_PUBLIC_KERNEL_MODULES = {"_kernels", "_kernels_frame", "_kernels_model", "_kernels_transform", "_numba_config"}
"""The model's kernel modules: private to the model's packages by the leading underscore of their
file names (numba's cache convention), but the model's kernels are there for every engine."""


def test_the_report_stage_imports_no_engine():
    engines = ("reference_mesh", "idm.search", "harness.brute_force", "harness.engines", "harness.service",
               "harness.runner", "harness.view3d", "pyvista")
    bad = []
    for f in _files("harness/report"):
        for module, names in _imports(f):
            full = [module] + [f"{module}.{n}" for n in names]
            if any(m == e or m.startswith(e + ".") for m in full for e in engines):
                bad.append(f"{f.relative_to(ROOT)}: {module} {names}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("package", cv.PROJECT_PACKAGES)
def test_no_module_imports_in_a_circle(package):
    """Module-level imports between the project's modules form no cycle (function-level imports are
    how a module defers a dependency, and are allowed to point back)."""
    graph = {}
    for f in _files(package):
        name = ".".join(f.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
        tree = ast.parse(f.read_text(encoding="utf-8"))
        deps = set()
        for node in tree.body:
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                for module, names in _imports_of(node, f):
                    for m in [module] + [f"{module}.{n}" for n in names]:
                        if cv._module_file(m, ROOT) is not None and m.split(".")[0] == package and m != name:
                            deps.add(m)
        graph[name] = deps
    # parents import their children freely (a package's __init__ re-exports); a child importing its
    # own package's __init__ is not a cycle of modules either
    for name in graph:
        graph[name] = {d for d in graph[name] if not name.startswith(d + ".") and not d.startswith(name + ".")}
    seen, stack, cycle = set(), [], []

    def visit(n):
        if n in stack:
            cycle.append(stack[stack.index(n):] + [n])
            return
        if n in seen:
            return
        seen.add(n)
        stack.append(n)
        for d in sorted(graph.get(n, ())):
            visit(d)
        stack.pop()

    for n in sorted(graph):
        visit(n)
    assert not cycle, " -> ".join(cycle[0])


def _imports_of(node, path):
    rel = path.relative_to(ROOT).with_suffix("")
    package = list(rel.parts[:-1])
    if isinstance(node, ast.Import):
        return [(a.name, []) for a in node.names]
    if node.level:
        base = package[: len(package) - node.level + 1]
        mod = ".".join(base + ([node.module] if node.module else []))
    else:
        mod = node.module or ""
    return [(mod, [a.name for a in node.names])]


def test_every_kernel_package_path_named_here_exists():
    for m in MODEL:
        assert cv._module_file(m, ROOT) is not None, m
    assert Path(ROOT / "idm" / "search" / "render.py").is_file()
