"""Ctrl-C (SIGINT) that is never lost.

Python turns SIGINT into a ``KeyboardInterrupt`` raised wherever the main thread happens to be.
Where that is a weakref callback, a ``__del__`` or a library that catches broad exceptions, the
exception is swallowed ("Exception ignored in ...") and the program carries on: a gate could then
report "pass" and exit 0 after the user interrupted it.  ``guard()`` installs a handler that also
records the signal; ``check()`` re-raises it at the points where a result would be published (the
report swap, the gate's verdict), and the CLI turns any recorded interrupt into exit 130.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

_received = threading.Event()


def _handler(signum, frame):
    _received.set()
    raise KeyboardInterrupt


def received():
    """Whether a SIGINT arrived while ``guard`` was active (even one whose exception was swallowed)."""
    return _received.is_set()


def check():
    """Raise KeyboardInterrupt if a SIGINT arrived under ``guard`` (call before publishing a result)."""
    if _received.is_set():
        raise KeyboardInterrupt


@contextmanager
def guard():
    """Record every SIGINT while the block runs (main thread only; elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _received.clear()
    previous = signal.signal(signal.SIGINT, _handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        _received.clear()
