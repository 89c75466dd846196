"""Versions of the code behind a result, read from the source itself.

A cached frame or sweep point is valid only for the code that made it.  Its version is a digest
of **every source file of every package its code imports**: starting from the modules that make
the result (an engine's module, the sweep's measurement), ``source_files`` follows their imports
through the project's packages (``idm``, ``reference_mesh``, ``harness``) by reading each file's
syntax tree, and takes every ``.py`` file of each package it reaches (so a helper module that is
imported dynamically from its own package is covered too).  What counts as an import:

* ``import a.b`` and ``from a import b`` anywhere in a file (function-level imports included),
  relative imports resolved against the file's package;
* a string constant that names a module of the file's own package (``"idm.search.minmax"`` in
  ``idm/search/__init__.py``), the way a package's registry imports its members lazily by name
  (a registry of *other* packages' engines, like ``idm.engine``'s, is a lookup table, not a
  dependency of whoever imports it);
* not the body of a module-level ``__getattr__`` (PEP 562): it runs only when that attribute is
  used, and whoever uses it imports its module too.

The digest also holds the versions of the libraries whose numbers the results depend on
(numpy, numba, llvmlite, embreex) and of Python.  It is computed once per process per root.
"""

from __future__ import annotations

import ast
import hashlib
import re
import sys
from functools import lru_cache
from importlib import metadata
from pathlib import Path

PROJECT_PACKAGES = ("idm", "reference_mesh", "harness")
LIBRARIES = ("numpy", "numba", "llvmlite", "embreex")
_MODULE_NAME = re.compile(r"^(?:%s)(?:\.[A-Za-z_]\w*)*$" % "|".join(PROJECT_PACKAGES))
ROOT = Path(__file__).resolve().parent.parent
"""The folder that holds the project's packages."""


def _module_file(name, root):
    """The file of module ``name`` under ``root``, or None."""
    base = root.joinpath(*name.split("."))
    for p in (base.with_suffix(".py"), base / "__init__.py"):
        if p.is_file():
            return p
    return None


def _module_name(path, root):
    rel = path.relative_to(root).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _imported_names(path, root):
    """Module names ``path`` imports (absolute, project packages only, not yet resolved to files)."""
    tree = ast.parse(path.read_bytes(), filename=str(path))
    package = _module_name(path, root)
    if path.name != "__init__.py":
        package = package.rpartition(".")[0]
    skip = {id(n) for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "__getattr__"}
    names = []
    stack = [n for n in tree.body if id(n) not in skip]
    while stack:
        node = stack.pop()
        stack.extend(ast.iter_child_nodes(node))
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            names.append(mod)
            names += [f"{mod}.{a.name}" for a in node.names]      # ``from pkg import submodule``
        elif (isinstance(node, ast.Constant) and isinstance(node.value, str) and _MODULE_NAME.match(node.value)
              and node.value.rpartition(".")[0] == package):
            names.append(node.value)
    return [n for n in names if n.split(".")[0] in PROJECT_PACKAGES]


def _with_parents(name):
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts) + 1)]


def source_files(modules, root=None):
    """Every ``.py`` file of every project package that ``modules`` import, directly or not (sorted)."""
    root = Path(root or ROOT).resolve()
    seen, files, todo = set(), set(), [m for name in modules for m in _with_parents(name)]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        path = _module_file(name, root)
        if path is None:
            continue                      # an attribute imported with ``from``, not a module
        files.add(path)
        for imported in _imported_names(path, root):
            todo += [m for m in _with_parents(imported) if m not in seen]
    packages = {p.parent for p in files}
    return sorted(f for d in packages for f in d.glob("*.py"))


def _library_versions():
    out = [f"python {sys.version_info.major}.{sys.version_info.minor}.{sys.version_info.micro}"]
    for lib in LIBRARIES:
        try:
            out.append(f"{lib} {metadata.version(lib)}")
        except metadata.PackageNotFoundError:
            out.append(f"{lib} -")
    return "; ".join(out)


@lru_cache(maxsize=None)
def _digest(modules, root):
    root = Path(root)
    h = hashlib.sha256(_library_versions().encode())
    for f in source_files(modules, root):
        h.update(f.relative_to(root).as_posix().encode() + b"\0")
        h.update(f.read_bytes())
    return h.hexdigest()[:20]


def code_version(*modules, root=None):
    """Digest of the source of ``modules`` and of everything they import (see the module docstring)."""
    return _digest(tuple(sorted(modules)), str(Path(root or ROOT).resolve()))


def engine_version(engine, root=None):
    """The code version of a registered engine: its class's module and all it imports."""
    from idm.engine import get_engine

    cls = get_engine(engine) if isinstance(engine, str) else engine
    return code_version(cls.__module__, root=root)
