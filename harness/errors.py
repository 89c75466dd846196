"""The harness's error type for bad command-line and suite input (exit 2 from the CLI).

``idm.SceneError`` covers scene files; ``UsageError`` covers everything else a user
types or writes for the harness (options, suite files, output folders).  Both carry
one line, ``<file or option>: <key>: expected ...``, and the CLI prints it and exits 2.
"""


class UsageError(ValueError):
    """Bad command-line or suite input (exit 2)."""


__all__ = ["UsageError"]
