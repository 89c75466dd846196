"""The shape of the numba kernels: short argument lists (named records instead of long
positional lists, e.g. ``idm.search._kernels_records``)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_PARAMS = 12

EXPECTED_OVER = set()
"""Functions still over the limit (none): a reshaped one must leave the set, so it only shrinks."""


def _kernel_files():
    return sorted(p for p in ROOT.glob("**/_kernels*.py")
                  if not any(part.startswith(".") for part in p.relative_to(ROOT).parts))


def _over_the_limit():
    over = {}
    for path in _kernel_files():
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                a = node.args
                n = len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs) + bool(a.vararg) + bool(a.kwarg)
                if n > MAX_PARAMS:
                    over[f"{path.relative_to(ROOT).as_posix()}:{node.name}"] = n
    return over


def test_no_kernel_function_takes_more_than_12_parameters():
    files = [p.relative_to(ROOT).as_posix() for p in _kernel_files()]
    assert "idm/search/_kernels_minmax.py" in files and "idm/search/_kernels_paper.py" in files, files
    over = _over_the_limit()
    assert not set(over) - EXPECTED_OVER, {k: over[k] for k in set(over) - EXPECTED_OVER}
    assert not EXPECTED_OVER - set(over), f"reshaped, drop from EXPECTED_OVER: {sorted(EXPECTED_OVER - set(over))}"
