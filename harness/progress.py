"""A one-line progress display on stderr for long commands; silent unless stderr is a terminal."""

from __future__ import annotations

import sys
import time


class Progress:
    """``with Progress(total) as p: p.step("rendering reference")`` shows
    ``[3/12 0:07] scene: rendering reference`` and rewrites it in place."""

    def __init__(self, total, stream=None, enabled=None):
        self.stream = stream or sys.stderr
        self.enabled = (self.stream.isatty() if hasattr(self.stream, "isatty") else False) \
            if enabled is None else enabled
        self.total = max(int(total), 1)
        self.done = 0
        self.t0 = time.monotonic()
        self._width = 0

    def _show(self, text):
        if not self.enabled:
            return
        el = int(time.monotonic() - self.t0)
        line = f"[{min(self.done + 1, self.total)}/{self.total} {el // 60}:{el % 60:02d}] {text}"
        line = line[:119]
        pad = max(self._width - len(line), 0)
        self.stream.write("\r" + line + " " * pad)
        self.stream.flush()
        self._width = len(line)

    def step(self, text):
        """Show what is being done now (the count advances on ``advance``)."""
        self._show(text)

    def advance(self, n=1):
        self.done += n

    def close(self):
        if self.enabled and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()
            self._width = 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
