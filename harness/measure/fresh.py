"""Run one measurement in a fresh Python process: its own imports, caches and peak memory.

``run(function, *args)`` starts ``python harness/measure/fresh.py MODULE FILE NAME ARGS_JSON``: the
child loads the module *file* that defines ``function`` under the module's own name (so a
measurement written here can time another checkout's packages through ``pythonpath``, its
relative imports resolved there), calls ``function(*args)`` and prints its JSON result on a line
of its own, after ``RESULT``.  Lines the function prints that start with ``PROGRESS`` are handed
to ``on_progress`` as they come; the last other line explains a failure.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

RESULT = "RESULT "
PROGRESS = "PROGRESS "


class FreshProcessFailed(RuntimeError):
    """The child process ended without its result."""


def run(function, *args, pythonpath=None, cwd=None, env=None, on_progress=None):
    """``function(*args)`` in a fresh process; returns its (JSON-decoded) result.

    pythonpath : a checkout whose packages the child imports (default: this one)
    env : extra environment variables of the child
    on_progress : callable(text) for each PROGRESS line
    """
    source = Path(sys.modules[function.__module__].__file__).resolve()
    child_env = dict(os.environ, **(env or {}))
    if pythonpath is not None:
        child_env["PYTHONPATH"] = str(Path(pythonpath).resolve())
    cmd = [sys.executable, str(Path(__file__).resolve()), function.__module__, str(source), function.__name__,
           json.dumps(list(args))]
    result, other = None, []
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=child_env,
                          cwd=cwd) as proc:
        for line in proc.stdout:
            if line.startswith(RESULT):
                result = json.loads(line[len(RESULT):])
            elif line.startswith(PROGRESS):
                if on_progress is not None:
                    on_progress(line[len(PROGRESS):].strip())
            elif line.strip():
                other = (other + [line.strip()])[-20:]
    if result is None:
        raise FreshProcessFailed(f"{function.__name__} failed in a fresh process (exit {proc.returncode}): "
                                 f"{other[-1] if other else 'no output'}")
    return result


def _main(argv):
    import importlib
    import importlib.util

    module_name, source, name, args = argv[1], argv[2], argv[3], json.loads(argv[4])
    importlib.import_module(module_name.rpartition(".")[0])          # its package, from PYTHONPATH
    spec = importlib.util.spec_from_file_location(module_name, source)
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    spec.loader.exec_module(module)
    out = getattr(module, name)(*args)
    print(RESULT + json.dumps(out, default=float), flush=True)


if __name__ == "__main__":
    # run as a script: sys.path[0] is this folder, not a checkout; the packages come from PYTHONPATH
    # (or the installed project)
    sys.path.pop(0)
    _main(sys.argv)
