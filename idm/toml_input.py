"""The one TOML reader of the project: scene files and suite files alike.

``read_toml(path, source, error)`` parses a file; ``Reader(source, error)`` gives
typed access to its tables.  Every problem is raised as ``error`` (``SceneError``
for scenes, ``harness.errors.UsageError`` for suites) with one message style::

    <file>: <key>: expected <what>, got <value>
"""

from __future__ import annotations

import difflib
import math
import tomllib

import numpy as np


def read_toml(path, source, error=ValueError):
    """The parsed table of the TOML file ``path`` (``source``: the name used in messages)."""
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{source}: TOML syntax: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{source}: file: expected a readable UTF-8 TOML file ({exc})") from None


def did_you_mean(word, names):
    """``" (did you mean 'x'?)"`` for the closest of ``names`` to a misspelt ``word``, else ``""``
    (difflib's ratio >= 0.6, its default: ``image_pnsr`` finds ``image_psnr``, ``radiuss`` ``radius``)."""
    close = difflib.get_close_matches(str(word), [str(n) for n in names], n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


class Reader:
    """Typed access to a TOML table with errors naming the file and key."""

    def __init__(self, source, error=ValueError):
        self.source = source
        self.error = error

    def fail(self, key, expected, got=None, have_got=False, hint=""):
        msg = f"{self.source}: {key}: expected {expected}"
        if have_got:
            msg += f", got {got!r}"
        raise self.error(msg + hint)

    def table(self, data, key, allowed, required=()):
        if not isinstance(data, dict):
            self.fail(key, "a table", data, True)
        for k in data:
            if allowed is not None and k not in allowed:
                self.fail(f"{key}.{k}" if key else k, f"one of the keys {', '.join(sorted(allowed))}"
                          f"{did_you_mean(k, allowed)}")
        for k in required:
            if k not in data:
                self.fail(f"{key}.{k}" if key else k, "this key to be present")
        return data

    def number(self, data, key, path, default=None, lo=None, lo_open=False, hi=None):
        if key not in data:
            if default is None:
                self.fail(path, "a number (missing)")
            return float(default)
        val = data[key]
        if isinstance(val, bool) or not isinstance(val, (int, float)):
            self.fail(path, "a number", val, True)
        val = float(val)
        if not math.isfinite(val):
            self.fail(path, "a finite number", val, True)
        if lo is not None and (val < lo or (lo_open and val == lo)):
            self.fail(path, f"a number {'>' if lo_open else '>='} {lo:g}", val, True)
        if hi is not None and val > hi:
            self.fail(path, f"a number <= {hi:g}", val, True)
        return val

    def vector(self, data, key, path, n=3, default=None):
        if key not in data:
            if default is None:
                self.fail(path, f"a list of {n} numbers (missing)")
            return np.asarray(default, dtype=np.float64)
        val = data[key]
        if (not isinstance(val, list) or len(val) != n
                or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in val)):
            self.fail(path, f"a list of {n} numbers", val, True)
        arr = np.asarray(val, dtype=np.float64)
        if not np.all(np.isfinite(arr)):
            self.fail(path, f"a list of {n} finite numbers", val, True)
        return arr

    def string(self, data, key, path, default=None, choices=None):
        if key not in data:
            if default is None:
                self.fail(path, "a string (missing)")
            return default
        val = data[key]
        if not isinstance(val, str):
            self.fail(path, "a string", val, True)
        if choices is not None and val not in choices:
            self.fail(path, f"one of {', '.join(choices)}", val, True, did_you_mean(val, choices))
        return val

    def integer(self, data, key, path, default=None, lo=None):
        if key not in data:
            if default is None:
                self.fail(path, "an integer (missing)")
            return default
        val = data[key]
        if isinstance(val, bool) or not isinstance(val, int):
            self.fail(path, "an integer", val, True)
        if lo is not None and val < lo:
            self.fail(path, "a positive integer" if lo == 1 else f"an integer >= {lo}", val, True)
        return val

    def boolean(self, data, key, path, default=None):
        if key not in data:
            if default is None:
                self.fail(path, "true or false (missing)")
            return default
        val = data[key]
        if not isinstance(val, bool):
            self.fail(path, "true or false", val, True)
        return val

    def resolution(self, value, path):
        """[width, height], two positive integers."""
        if (not isinstance(value, list) or len(value) != 2
                or any(isinstance(x, bool) or not isinstance(x, int) for x in value) or min(value) < 1):
            self.fail(path, "[width, height], two positive integers", value, True)
        return [int(value[0]), int(value[1])]


def _value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return '"' + "".join(c if c.isprintable() and c not in '"\\' else f"\\u{ord(c):04x}" for c in v) + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, np.generic):
        return _value(v.item())
    raise TypeError(f"no TOML form for {type(v).__name__}")


def _key(k):
    k = str(k)
    return k if k and all(c.isalnum() or c in "_-" for c in k) else _value(k)


def dumps(data):
    """TOML text of a table of scalars, lists, tables and arrays of tables (what ``read_toml`` reads
    back to the same values: floats by their shortest round-trip repr)."""
    lines, tables = [], []
    for k, v in data.items():
        if isinstance(v, dict):
            tables.append((k, v, False))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            tables.append((k, v, True))
        else:
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, v, array in tables:
        for item in (v if array else [v]):
            lines += ["", f"[[{_key(k)}]]" if array else f"[{_key(k)}]"]
            lines += [f"{_key(a)} = {_value(b)}" for a, b in item.items()]
    return "\n".join(lines).lstrip("\n") + "\n"


__all__ = ["Reader", "did_you_mean", "dumps", "read_toml"]
