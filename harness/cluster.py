"""The Dask cluster the harness runs on: a scheduler the user names, or a local one.

``connect(scheduler, workers)`` returns ``(client, local_cluster_or_None)``: with an address, a
client of that scheduler (an unreachable one is a ``UsageError``, exit 2); without, a
``distributed.LocalCluster`` on 127.0.0.1 (worker processes, one thread each, no dashboard on a
public address) that the caller closes with the client.
"""

from __future__ import annotations

import logging
import os

from .errors import UsageError


def connect(scheduler=None, workers=None):
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise UsageError(f"--scheduler: expected a reachable Dask scheduler at {scheduler!r} "
                             f"({type(exc).__name__}: {exc})") from None
    cluster = LocalCluster(n_workers=workers or min(2, os.cpu_count() or 1), threads_per_worker=1,
                           processes=True, host="127.0.0.1", dashboard_address="127.0.0.1:0",
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster
