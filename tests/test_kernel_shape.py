"""The shape of the numba kernels: short argument lists (named records instead of long
positional lists, ``idm.search._kernels_records``)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_PARAMS = 12


def _kernel_files():
    return sorted(p for p in ROOT.glob("**/_kernels*.py")
                  if not any(part.startswith(".") or part in ("build", "node_modules") for part in p.parts))


def test_no_kernel_function_takes_more_than_12_parameters():
    files = _kernel_files()
    assert any(p.name == "_kernels_minmax.py" for p in files) and len(files) >= 8, files
    over = []
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                a = node.args
                n = len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs) + bool(a.vararg) + bool(a.kwarg)
                if n > MAX_PARAMS:
                    over.append(f"{path.relative_to(ROOT)}:{getattr(node, 'name', 'lambda')} ({n})")
    assert not over, over
