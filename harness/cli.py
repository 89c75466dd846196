"""``idm-harness``: the command line (docs/design.md, Command line and exit codes).

Each subcommand lives in ``harness/commands/<name>.py`` and defines
``add_arguments(parser)`` and ``main(args) -> int``.  Exit codes: 0 ok, 1 a gate
or check failed, 2 bad input (one clear line on stderr, no traceback).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from idm.scene import SceneError

from .errors import UsageError

COMMANDS = {
    "run": "render IDM, the reference mesh and bump mapping, compare, write an HTML report",
    "gate": "run a suite of scenes against metric thresholds (exit 1 on a breach)",
    "bench": "benchmark IDM against the reference mesh and bump mapping (prints figures)",
    "sweep": "speed against error over IDM tolerance and mesh density",
    "stress": "the hard-case suite (poles, axis, seam, grazing, scale extremes)",
    "figures": "the paper's figures reproduced side by side",
    "trace": "every step of the search for one ray",
}


def _available():
    found = {}
    for name, help_text in COMMANDS.items():
        try:
            found[name] = (importlib.import_module(f"harness.commands.{name}"), help_text)
        except ModuleNotFoundError as exc:
            if exc.name != f"harness.commands.{name}":
                raise
    return found


class OneLineErrors(argparse.ArgumentParser):
    """argparse with usage errors as one line on stderr (exit 2), not a usage dump."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser():
    parser = OneLineErrors(prog="idm-harness",
                     description="idm-harness: render inverse displacement mapping, the reference mesh and bump "
                                 "mapping, compare them, gate and stress them.",
                     epilog="Exit codes: 0 ok, 1 a gate or check failed, 2 bad input (one line on stderr). "
                            "Scene files: docs/scenes.md; contracts (surfaces, Hits/Frame fields, flags): "
                            "docs/design.md; commands: README.md.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules = _available()
    for name, (module, help_text) in modules.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(p)
        p.set_defaults(_main=module.main)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    try:
        return int(args._main(args) or 0)
    except (SceneError, UsageError) as exc:
        print(f"idm-harness {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("idm-harness: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
