"""``idm-harness``: the command line (docs/design.md, Command line and exit codes).

Each subcommand lives in ``harness/commands/<name>.py`` and defines
``add_arguments(parser)`` and ``main(args) -> int``.  Exit codes: 0 ok, 1 a gate
or check failed, 2 bad input (one clear line on stderr, no traceback).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .errors import UsageError
from .safe_text import printable

COMMANDS = {
    "run": "render IDM, the reference mesh and bump mapping, compare, write an HTML report",
    "gate": "run a suite of scenes against metric thresholds (exit 1 on a breach)",
    "bench": "benchmark IDM against the reference mesh and bump mapping (prints figures)",
    "sweep": "speed against error over IDM tolerance and mesh density",
    "stress": "the hard-case suite (poles, axis, seam, grazing, scale extremes)",
    "figures": "the paper's figures reproduced side by side, and its claims measured",
    "trace": "every step of the search for one ray",
    "rays": "write the scene's exact camera rays to a file, for renderers outside this project",
    "compare": "judge an outside renderer's frame file against the reference (the report of run)",
}


_ARGV = []
"""The argument list of the command ``main`` runs (``harness.runner.command_line`` shows it on the
report, as typed, whether from ``idm-harness``, ``python -m harness.cli`` or ``main([...])``)."""


def running_argv():
    """The arguments of the command being run (after the program name), or [] outside ``main``."""
    return list(_ARGV)


RENDERING = ("run", "gate", "bench", "sweep", "stress", "figures", "trace", "rays", "compare")
"""Commands that render, and so take ``--memory-limit`` (``idm.limits``)."""


def _memory_size(text):
    from idm.limits import parse_size

    try:
        return parse_size(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _available():
    found = {}
    for name, help_text in COMMANDS.items():
        try:
            found[name] = (importlib.import_module(f"harness.commands.{name}"), help_text)
        except ModuleNotFoundError as exc:
            if exc.name != f"harness.commands.{name}":
                raise
    return found


def version():
    """The installed distribution's version (``pyproject.toml`` of this checkout when not installed)."""
    from importlib import metadata

    try:
        return metadata.version("idm-harness")
    except metadata.PackageNotFoundError:
        import tomllib
        from pathlib import Path

        pyproject = Path(__file__).resolve().parent.parent / "pyproject.toml"
        return tomllib.loads(pyproject.read_text(encoding="utf-8"))["project"]["version"]


class OneLineErrors(argparse.ArgumentParser):
    """argparse with usage errors as one line on stderr (exit 2), not a usage dump; an unknown
    option is refused by the subcommand it was given to (``idm-harness gate: error: ...``)."""

    subcommands = None                  # {name: parser}, set on the top-level parser

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")

    def parse_args(self, args=None, namespace=None):
        ns, extra = self.parse_known_args(args, namespace)
        if extra:
            owner = (self.subcommands or {}).get(getattr(ns, "command", None), self)
            owner.error(f"unrecognized arguments: {' '.join(extra)}")
        return ns


def build_parser():
    parser = OneLineErrors(prog="idm-harness",
                     description="idm-harness: render inverse displacement mapping, the reference mesh and bump "
                                 "mapping, compare them, gate and stress them.",
                     epilog="Exit codes: 0 ok, 1 a gate or check failed, 2 bad input (one line on stderr). "
                            "Scene files: docs/scenes.md; contracts (surfaces, Hits/Frame fields, flags): "
                            "docs/design.md; commands: README.md.")
    parser.add_argument("--version", action="version", version=f"idm-harness {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    parser.subcommands = sub.choices
    modules = _available()
    for name, (module, help_text) in modules.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(p)
        if name in RENDERING:
            from idm.limits import DEFAULT_FRACTION

            p.add_argument("--memory-limit", type=_memory_size, metavar="SIZE",
                           help="refuse scenes whose estimated memory exceeds SIZE (e.g. 8G, 512M; default: "
                                f"{int(100 * DEFAULT_FRACTION)} %% of this machine's memory, or $IDM_MEMORY_LIMIT)")
        p.set_defaults(_main=module.main)
    return parser


def main(argv=None):
    """Run the command line; returns the exit code (0 ok, 1 a check failed, 2 bad input, 130 interrupted).

    Everything heavy (the commands' modules, numpy, numba, the engines) is imported in here, under
    the interrupt guard, so Ctrl-C during an import is "interrupted" (130), not a traceback.
    """
    from . import interrupts

    args = None
    try:
        with interrupts.guard():
            from idm.limits import MemoryLimitError, set_memory_limit
            from idm.scene import SceneError

            try:
                parser = build_parser()
                try:
                    args = parser.parse_args(argv)
                except SystemExit as exc:           # --help, --version (0) and usage errors (2), printed
                    return exc.code if isinstance(exc.code, int) else 2
                if not getattr(args, "command", None):
                    parser.print_help()
                    return 2
                set_memory_limit(getattr(args, "memory_limit", None))
                _ARGV[:] = [str(a) for a in (sys.argv[1:] if argv is None else argv)]
                code = int(args._main(args) or 0)
                interrupts.check()              # a SIGINT swallowed on the way is still an interrupt
                return code
            except (SceneError, UsageError, MemoryLimitError) as exc:
                print(f"idm-harness {args.command}: error: {printable(exc, newlines=False)}", file=sys.stderr)
                return 2
            finally:
                set_memory_limit(None)
                _ARGV[:] = []
    except KeyboardInterrupt:
        print("idm-harness: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    # ``python -m harness.cli`` runs this file as ``__main__``, a second copy of the module whose
    # UsageError the commands (importing ``harness.cli``) do not raise: run the real one.
    from harness.cli import main as _main

    sys.exit(_main())
