"""Progress lines on stderr for long commands, terminal or not (``-q`` turns them off).

On a terminal one line is rewritten in place; anywhere else (a pipe, a CI log, a file) each new
step is a plain line of its own, so the first run's long numba compile is never silent."""

from __future__ import annotations

import sys
import time


class Progress:
    """``with Progress(total) as p: p.step("rendering reference")`` shows
    ``[3/12 0:07] scene: rendering reference``: rewritten in place on a terminal, one line per
    step elsewhere.  ``enabled=False`` (the commands' ``-q``) prints nothing."""

    def __init__(self, total, stream=None, enabled=None):
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.enabled = True if enabled is None else bool(enabled)
        self.total = max(int(total), 1)
        self.done = 0
        self.t0 = time.monotonic()
        self._width = 0
        self._last = None

    def _show(self, text):
        if not self.enabled:
            return
        el = int(time.monotonic() - self.t0)
        line = f"[{min(self.done + 1, self.total)}/{self.total} {el // 60}:{el % 60:02d}] {text}"
        if not self.tty:
            key = (min(self.done + 1, self.total), text)
            if key != self._last:                  # a plain line per new step, not per repeat of it
                self.stream.write(line + "\n")
                self.stream.flush()
                self._last = key
            return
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
        if self.enabled and self.tty and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()
            self._width = 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
