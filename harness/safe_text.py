"""Text from users (scene and suite names, labels, notes) made safe for where it goes.

A name may hold any character TOML allows, control characters included.  Raw on a terminal,
``\\x1b[2J`` clears the screen and ``\\r`` overwrites a line; in XML 1.0 most control characters
are not allowed at all, not even as character references, so a JUnit file holding one is not
well-formed and CI rejects it.  Both get the same visible escape, ``\\xNN`` / ``\\uNNNN``, so the
name a user sees on the terminal is the one in junit.xml.
"""

from __future__ import annotations

import re

_TERMINAL_UNSAFE = re.compile(r"[\x00-\x08\x0b-\x1f\x7f-\x9f\u2028\u2029\ud800-\udfff]")
"""C0 (tab and newline kept), DEL, C1, the Unicode line separators, lone surrogates."""

_XML_UNSAFE = re.compile(r"[^\x09\x0a\x0d\x20-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]|[\x7f-\x9f]")
"""Everything XML 1.0 forbids (``Char`` production), plus DEL and C1 (allowed but discouraged)."""


def _escape(match):
    c = match.group(0)
    return f"\\x{ord(c):02x}" if ord(c) < 0x100 else f"\\u{ord(c):04x}"


def printable(text, newlines=True):
    """``text`` with control characters shown as ``\\xNN`` (``newlines=False``: ``\\n`` too)."""
    s = _TERMINAL_UNSAFE.sub(_escape, str(text))
    return s if newlines else s.replace("\n", "\\x0a")


def xml_text(text):
    """``text`` with every character XML 1.0 cannot hold shown as ``\\xNN`` (escape ``<&>`` after)."""
    return _XML_UNSAFE.sub(_escape, str(text))


__all__ = ["printable", "xml_text"]
