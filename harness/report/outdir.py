"""Write a report folder completely or not at all.

``report_folder(out)`` is a context manager that yields a fresh temporary folder
next to ``out`` (same file system, so the final move is a rename).  When the
block succeeds the folder gets the marker file and replaces ``out``; when it
fails the temporary folder is removed and ``out`` is left as it was.

``out`` may be missing, an empty folder, or a previous report of ours (it holds
``MARKER``).  Anything else — a file, a symlink, a folder of the user's — is
refused with a UsageError (exit 2) rather than overwritten.  Nothing outside
``out`` is touched except the hidden temporary siblings ``.<name>.tmp-<host>-<pid>-*`` /
``.<name>.old-<host>-<pid>-*``, which exist only while a run writes or swaps.  A run killed
with SIGKILL cannot remove its own; the next run writing next to ``out`` removes every one
whose process (same host, that pid) is gone.  The swap and the check of ``out`` hold an exclusive
``flock`` on the parent folder, so two processes writing the same ``out`` take turns (the
last one wins) instead of renaming into each other, and neither sees the other's swap
half-way.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import socket
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

from .. import interrupts
from ..errors import UsageError

MARKER = ".idm-harness-report"


SLUG_MAX = 80
"""Longest slug (file and folder names are limited to 255 bytes; ``.<slug>.tmp-xxxxxxxx`` and
``<slug>.html`` must fit): a longer name keeps its first characters and a digest of the whole."""


def slugify(text):
    """A file-name-safe form of a scene label (letters, digits, '.', '_', '-'), at most ``SLUG_MAX``."""
    s = re.sub(r"[^A-Za-z0-9._-]+", "-", str(text)).strip("-.")
    if len(s) > SLUG_MAX:
        digest = hashlib.sha256(str(text).encode("utf-8", "surrogatepass")).hexdigest()[:10]
        s = s[:SLUG_MAX - 11].rstrip("-.") + "-" + digest
    return s or "scene"


def is_report_folder(path):
    """True if ``path`` is a folder written by this tool (it holds a valid marker)."""
    path = Path(path)
    if path.is_symlink() or not path.is_dir():
        return False
    try:
        data = json.loads((path / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and data.get("tool") == "idm-harness"


def check_output_folder(out):
    """Raise UsageError unless ``out`` may be (re)written; call before any long work.

    The check holds the parent folder's lock (as the swap does), so it never sees another
    process's swap half-way: ``out`` renamed away and a new report already renamed in
    between reading its marker and listing it would look like a folder of the user's."""
    import fcntl

    out = Path(out)
    parent = out.absolute().parent
    try:
        fd = os.open(parent, os.O_RDONLY) if parent.is_dir() else None
    except OSError:                     # an unreadable parent: the check below says what is wrong
        fd = None
    try:
        if fd is not None:
            fcntl.flock(fd, fcntl.LOCK_EX)
        _check_unlocked(out)
    finally:
        if fd is not None:
            os.close(fd)                # releases the lock


def _check_unlocked(out):
    if out.is_symlink():
        raise UsageError(f"{out}: output folder is a symbolic link; refusing to replace it")
    if out.exists():
        if not out.is_dir():
            raise UsageError(f"{out}: output path exists and is not a folder; refusing to overwrite it")
        if not is_report_folder(out) and any(out.iterdir()):
            raise UsageError(f"{out}: output folder exists and is not an idm-harness report "
                             f"(no {MARKER} marker); refusing to overwrite it, choose another --out")
    parent = _existing_ancestor(out.absolute().parent)
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"{out}: cannot write the output folder ({parent} is not writable)")


def _existing_ancestor(p):
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _umask_mode():
    mask = os.umask(0)
    os.umask(mask)
    return 0o777 & ~mask


def _owner_tag():
    host = re.sub(r"[^A-Za-z0-9_.]+", "_", socket.gethostname())[:40] or "host"
    return f"{host}-{os.getpid()}"


def _process_gone(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except (PermissionError, OverflowError, ValueError):
        return False
    return False


def remove_stale_siblings(out):
    """Remove ``.<name>.tmp-*`` / ``.<name>.old-*`` siblings of ``out`` left by dead processes of this
    host (a SIGKILL mid-run); returns the paths removed."""
    out = Path(out)
    parent = out.absolute().parent
    host = _owner_tag().rsplit("-", 1)[0]
    removed = []
    try:
        entries = list(parent.iterdir())
    except OSError:
        return removed
    for p in entries:
        for kind in ("tmp", "old"):
            prefix = f".{out.name}.{kind}-"
            if not p.name.startswith(prefix) or p.is_symlink() or not p.is_dir():
                continue
            parts = p.name[len(prefix):].rsplit("-", 2)
            if len(parts) == 3 and parts[0] == host and parts[1].isdigit() and _process_gone(int(parts[1])):
                shutil.rmtree(p, ignore_errors=True)
                removed.append(p)
    return removed


@contextmanager
def _parent_lock(parent):
    """An exclusive flock on the folder ``parent`` for the block (no lock file is left behind)."""
    import fcntl

    fd = os.open(parent, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)                 # releases the lock


@contextmanager
def report_folder(out, meta=None):
    """Yield a temporary folder; on success it atomically becomes ``out``.

    Parameters
    ----------
    out : the report folder to create or replace
    meta : optional dict stored in the marker file (command, version ...)
    """
    out = Path(out)
    check_output_folder(out)
    parent = out.absolute().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        remove_stale_siblings(out)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-{_owner_tag()}-", dir=parent))
    except OSError as exc:
        raise UsageError(f"{out}: cannot create the output folder ({exc.strerror or exc})") from None
    try:
        os.chmod(tmp, _umask_mode())
        yield tmp
        marker = {"tool": "idm-harness", "kind": "report", "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        marker.update(meta or {})
        (tmp / MARKER).write_text(json.dumps(marker, indent=1, default=str), encoding="utf-8")
        interrupts.check()                         # a swallowed Ctrl-C publishes nothing
        with _parent_lock(parent):
            _swap_in(tmp, out)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise UsageError(f"{out}: cannot write the report ({exc.strerror or exc})") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _swap_in(tmp, out):
    """Replace ``out`` (missing, empty, or ours) by ``tmp`` with renames only."""
    _check_unlocked(out)                           # it may have changed while we worked (lock held)
    if not out.exists():
        os.rename(tmp, out)
        return
    if not any(out.iterdir()):
        out.rmdir()
        os.rename(tmp, out)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-{_owner_tag()}-", dir=out.absolute().parent))
    old.rmdir()
    os.rename(out, old)
    try:
        os.rename(tmp, out)
    except OSError:
        os.rename(old, out)                        # put the previous report back
        raise
    shutil.rmtree(old, ignore_errors=True)         # verified ours: it held the marker
