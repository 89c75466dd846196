"""The one place for numba flags used by every kernel of the renderer.

* ``cache=True``: compiled kernels are cached on disk (CI compile time).
* ``fastmath=False``: fast-math would break conservative bounds, signed zeros and
  NaN/inf handling that the search relies on.
* ``nogil=True``: kernels release the GIL.
* ``error_model="numpy"``: division by zero gives inf/NaN instead of raising
  (the geometry code handles those values explicitly).
* numba's on-disk cache is keyed on each kernel's *own* source file only, not on
  the modules it calls: a changed ``idm.surfaces._kernels.py`` would leave stale machine code
  in the cache of ``_kernels_minmax.py``.  ``purge_stale_caches`` (run at import)
  keeps a digest of every kernel source of ``idm`` and of ``reference_mesh`` (whose
  ``_kernels_refine.py`` and ``_kernels_rebuild.py`` call idm's kernels) and deletes both packages' numba cache
  files when it changes.
* ``JIT_PARALLEL`` adds ``parallel=True`` for the ray-loop drivers (``prange``);
  per-ray work is independent, so results do not depend on the thread count.
"""

from __future__ import annotations

import hashlib
import os
from contextlib import contextmanager
from pathlib import Path

import numba

JIT = dict(cache=True, fastmath=False, nogil=True, error_model="numpy")
JIT_PARALLEL = dict(JIT, parallel=True)

njit = numba.njit


def kernel(fn=None, *, nrt=False, **extra):
    """``numba.njit`` with the project's flags (``@kernel`` or ``@kernel(inline="always")``).

    nrt : numba's reference counting of arrays.  Off by default: a kernel that only
        reads and writes the arrays it is given (borrowed from its caller, which
        holds them for the call) then makes no atomic increments and decrements of
        their counts on every call -- in the search's inner loop those were about a
        sixth of the time on one thread, and more on two, where both threads bump
        the same counts of the shared texture and pyramid.  ``nrt=True`` for a
        kernel that allocates an array or returns one.
    """
    opts = dict(JIT, _nrt=bool(nrt), **extra)     # always explicit: numba's callees inherit it otherwise
    if fn is None:
        return lambda f: numba.njit(**opts)(f)
    return numba.njit(**opts)(fn)


def parallel_kernel(fn):
    """``numba.njit(parallel=True)`` with the project's flags, for ray-loop drivers."""
    return numba.njit(**JIT_PARALLEL)(fn)


@kernel(inline="always")
def dealt_chunks(n, chunk, workers):
    """The round-robin deal of a parallel kernel: ``n`` rows in chunks of ``chunk``, to at
    most ``workers`` threads (``interleaved_workers``).  Returns (chunks, threads); thread w
    of ``prange(threads)`` takes chunks w, w + threads, ... (rows ``chunk_rows``)."""
    nchunks = (n + chunk - 1) // chunk
    return nchunks, max(1, min(workers, nchunks))


@kernel(inline="always")
def chunk_rows(c, chunk, n):
    """Rows [lo, hi) of chunk c of ``dealt_chunks``."""
    return c * chunk, min(n, (c + 1) * chunk)


def interleaved_workers(n_items):
    """How many workers a parallel kernel deals its ``n_items`` work items to, round-robin
    (its ``workers`` argument; worker w takes items w, w + nt, w + 2 nt, ...:
    ``for w in prange(nt)``): numba's current thread count, at most ``n_items``, at
    least 1.  (Passed in: ``numba.get_num_threads`` inside a kernel would stop numba
    caching it.)

    numba's OpenMP layer gives each thread one contiguous share of a ``prange`` whatever
    ``numba.set_parallel_chunksize`` says (measured: a loop whose second half costs 10x
    its first ran with the first half on one thread, the second on the other), so a
    frame whose costly rays sit in one half of the image ran at the speed of that half.
    Dealing the items keeps the shares alike for any layer."""
    return max(1, min(numba.get_num_threads(), int(n_items)))


@contextmanager
def parallel_region(threads):
    """``set_threads(threads)`` for the parallel kernels run inside (restored on exit).

    (The kernels deal their work round-robin, ``interleaved_workers``; which thread
    runs an iteration never changes its result.)"""
    prev = set_threads(threads)
    try:
        yield
    finally:
        set_threads(prev)


def set_threads(threads):
    """Set numba's thread count (None leaves it); returns the previous value."""
    prev = numba.get_num_threads()
    if threads is not None:
        numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
    return prev


_PACKAGE = Path(__file__).resolve().parent
# packages whose private modules hold kernels built with these flags: idm and the reference
# mesh (its certified refinement and float64 rebuild kernels call idm's kernels)
_KERNEL_PACKAGES = [p for p in (_PACKAGE, _PACKAGE.parent / "reference_mesh") if p.is_dir()]
_STAMP = "numba-sources.sha256"


def _kernel_sources():
    # the modules that hold kernels (private modules by convention) and the constants they read
    files = [_PACKAGE / "_numba_config.py", _PACKAGE / "hits.py", _PACKAGE / "tolerances.py"]
    for package in _KERNEL_PACKAGES:
        files += sorted(f for f in package.rglob("_*.py") if not f.name.startswith("__"))
    return [f for f in dict.fromkeys(files) if f.is_file()]


def _cache_folders():
    return [d for package in _KERNEL_PACKAGES for d in package.rglob("__pycache__") if d.is_dir()]


def purge_stale_caches():
    """Delete the package's numba cache files if any kernel source changed since they were written."""
    h = hashlib.sha256()
    for f in _kernel_sources():
        h.update(f.name.encode())
        h.update(f.read_bytes())
    digest = h.hexdigest()
    cache_dir = _PACKAGE / "__pycache__"
    stamp = cache_dir / _STAMP
    try:
        if stamp.is_file() and stamp.read_text().strip() == digest:
            return False
        for folder in _cache_folders():
            for f in folder.iterdir():
                if f.suffix in (".nbi", ".nbc"):
                    try:
                        f.unlink()
                    except OSError:
                        pass
        cache_dir.mkdir(exist_ok=True)
        tmp = cache_dir / f"{_STAMP}.{os.getpid()}"
        tmp.write_text(digest)
        os.replace(tmp, stamp)
        return True
    except OSError:          # a read-only install: nothing to purge
        return False


purge_stale_caches()
