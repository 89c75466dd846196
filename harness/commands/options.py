"""The options that several commands share, defined once so that each has one spelling and one form.

* a list option takes one or more values, separated by spaces or commas, and may be repeated:
  ``--only 13 14a``, ``--only 13,14a`` and ``--only 13 --only 14a`` are the same;
* a value that only one of the commands can use several of (``bench --subdivisions 1,4`` against
  ``run --subdivisions 2``) has the same name, metavar, type and choices everywhere;
* a boolean with a default that differs between commands is a ``--X`` / ``--no-X`` pair on every
  command that has it (``--cache`` / ``--no-cache``);
* ``--json [PATH]``: with a PATH the JSON is written there, with none (or ``-``) it is printed on stdout;
* ``--resolution WxH`` wherever frames are rendered; ``-q`` / ``--quiet`` everywhere.

Old spellings stay accepted as aliases (``bench --k``, ``stress --methods`` and ``--fast``, ``measure.accuracy --interp``);
``tests/test_cli_style.py`` walks every subcommand's parser and checks all of this.
"""

from __future__ import annotations

import argparse

# option string -> the aliases every command that has it accepts, in the order help shows them
ALIASES = {
    "--subdivisions": ("--subdivisions", "-k", "--k"),
    "--method": ("--method", "--methods"),
    "--interpolation": ("--interpolation", "--interp"),
    "--quiet": ("--quiet", "-q"),
    "--quick": ("--quick", "--fast"),
}


def positive_int(text):
    """An argparse type: an integer >= 1."""
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return n


def count(text):
    """An argparse type: an integer >= 0 (a count, a seed)."""
    try:
        n = int(text)
    except ValueError:
        n = -1
    if n < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return n


class ListAction(argparse.Action):
    """One or more values per occurrence, split on commas too, gathered over repeats (``VALUE[,VALUE…]``).

    ``type`` and ``choices`` apply to each value after the split (argparse would apply them to the
    unsplit ``"a,b"``), so a bad one is a usage error naming the option and the value."""

    def __init__(self, option_strings, dest, nargs="+", type=None, choices=None, split=True, **kw):
        self.item_type = type
        self.item_choices = tuple(choices) if choices is not None else None
        self.split = split
        super().__init__(option_strings, dest, nargs=nargs, **kw)

    def __call__(self, parser, namespace, values, option_string=None):
        current = getattr(namespace, self.dest, None)
        items = [] if current is None or current is self.default else list(current)
        for text in ([values] if isinstance(values, str) else values):
            for part in (str(text).split(",") if self.split else [str(text)]):
                part = part.strip()
                if not part:
                    continue
                if self.item_choices is not None and part not in self.item_choices:
                    from idm.toml_input import did_you_mean

                    parser.error(f"{option_string}: expected one of {', '.join(self.item_choices)}, got {part!r}"
                                 f"{did_you_mean(part, self.item_choices)}")
                if self.item_type is not None:
                    try:
                        part = self.item_type(part)
                    except (TypeError, ValueError, argparse.ArgumentTypeError) as exc:
                        what = str(exc) if isinstance(exc, argparse.ArgumentTypeError) else \
                            f"expected {'an integer' if self.item_type is int else 'a number'}, got {part!r}"
                        parser.error(f"{option_string}: {what}")
                items.append(part)
        setattr(namespace, self.dest, items)


def add_list(parser, *flags, metavar, help, type=None, choices=None, default=None, dest=None):
    kw = {"dest": dest} if dest else {}
    return parser.add_argument(*flags, action=ListAction, metavar=metavar, type=type, choices=choices,
                               default=default, help=help + " (several: space- or comma-separated, or repeated)",
                               **kw)


def add_pairs(parser, flag, *, metavar, help, dest=None):
    """A repeatable ``KEY=VALUE`` option, one pair per occurrence (a value may hold commas and spaces)."""
    kw = {"dest": dest} if dest else {}
    return parser.add_argument(flag, action=ListAction, nargs=None, split=False, default=[], metavar=metavar,
                               help=help + " (repeatable)", **kw)


def add_quick(parser, help):
    """``--quick``: the command's small, fast form (``--fast`` kept, the old spelling of ``stress``)."""
    parser.add_argument(*ALIASES["--quick"], action="store_true", dest="quick", help=help)


def add_quiet(parser, help="no progress lines"):
    parser.add_argument(*ALIASES["--quiet"], action="store_true", help=help)


def add_resolution(parser, help="override the camera resolution, e.g. 128x128"):
    parser.add_argument("--resolution", metavar="WxH", help=help)


def add_out(parser, help):
    parser.add_argument("--out", metavar="DIR", help=help)


def add_method(parser, *, several=False, default=None, help=None):
    """``--method M`` (``several``: a list of methods); choices: the registered methods."""
    from idm.search import METHODS

    if several:
        return add_list(parser, *ALIASES["--method"], metavar="M", choices=tuple(METHODS), default=default,
                        dest="method", help=help or "IDM methods")
    return parser.add_argument(*ALIASES["--method"], metavar="M", choices=tuple(METHODS), default=default,
                               dest="method", help=(help or "IDM method") + f" (one of {', '.join(METHODS)})")


def add_subdivisions(parser, *, several=False, help):
    if several:
        return add_list(parser, *ALIASES["--subdivisions"], metavar="K", type=int, dest="subdivisions", help=help)
    return parser.add_argument(*ALIASES["--subdivisions"], metavar="K", type=int, default=None,
                               dest="subdivisions", help=help)


def add_interpolation(parser, help="override every object's reconstruction"):
    from idm.texture.reconstruction import INTERPOLATIONS

    return parser.add_argument(*ALIASES["--interpolation"], metavar="NAME", choices=INTERPOLATIONS,
                               dest="interpolation", help=help + f" (one of {', '.join(INTERPOLATIONS)})")


def add_cache(parser, *, default, what, where="$IDM_HARNESS_CACHE or ~/.cache/idm-harness"):
    parser.add_argument("--cache", action=argparse.BooleanOptionalAction, default=default,
                        help=f"read and write {what} in the on-disk cache (harness/cache.py; default: "
                             f"{'on' if default else 'off'})")
    parser.add_argument("--cache-dir", metavar="DIR", help=f"cache folder (default: {where})")


def add_json(parser, help):
    parser.add_argument("--json", nargs="?", const="-", default=None, metavar="PATH",
                        help=help + " (with no PATH, or -, on stdout)")


def add_scheduler(parser, help):
    parser.add_argument("--scheduler", metavar="ADDRESS", help=help)
