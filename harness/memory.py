"""Peak resident memory of one piece of work in this process (Linux), for per-engine figures.

``getrusage``'s ``ru_maxrss`` is the high-water mark of the whole process so far:
after rendering IDM, the reference mesh and bump mapping one after the other it
is the same number for all three.  Linux can reset that mark (writing ``5`` to
``/proc/self/clear_refs``, Linux >= 4.0), so ``measure(fn)`` resets it, runs
``fn`` and reads ``VmHWM`` back: the peak resident memory *during* ``fn``, and
its excess over the resident memory when ``fn`` started (what the work added).
Where the reset is not available (another OS, a locked-down /proc) the figures
are ``None`` and the report says "not measured" rather than showing the process
mark as if it were the engine's.

In a long-lived process (a Dask worker that has measured other points) memory
that earlier work freed may still be resident in the allocator's heap; work that
reuses it would not raise the mark.  ``trim()`` before ``measure(fn)`` hands such
memory back to the system (glibc's ``malloc_trim``, where it exists), so that what
``fn`` touches is counted whether it is fresh or reused.
"""

from __future__ import annotations


def _status_bytes(field):
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) * 1024        # kB
    except (OSError, ValueError, IndexError):
        return None
    return None


def _reset_peak():
    try:
        with open("/proc/self/clear_refs", "w", encoding="ascii") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def trim():
    """Return the heap's free pages to the system (glibc); False where not available."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return bool(libc.malloc_trim(0) >= 0)
    except (OSError, AttributeError):
        return False


def available():
    """Can this process measure a piece of work's peak (the reset exists)?"""
    return _status_bytes("VmRSS") is not None and _reset_peak()


def measure(fn):
    """Run ``fn()``; return (its result, {"peak_rss_bytes", "extra_rss_bytes"}) (None where unknown)."""
    start = _status_bytes("VmRSS")
    ok = start is not None and _reset_peak()
    result = fn()
    peak = _status_bytes("VmHWM") if ok else None
    mem = {"peak_rss_bytes": peak, "extra_rss_bytes": max(peak - start, 0) if peak is not None else None}
    return result, mem
