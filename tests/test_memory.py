"""harness.memory: the peak resident memory of one piece of work, in a process that has
already done other work (as a sweep's Dask worker has)."""

import numpy as np
import pytest

from harness import memory

pytestmark = pytest.mark.skipif(not memory.available(), reason="the kernel's peak mark cannot be reset here")

MB = 2**20


def _heap_work(total=96 * MB, piece=32 * 1024):
    """Touch ``total`` bytes in pieces small enough to come from the allocator's heap."""
    pieces = [np.ones(piece // 8) for _ in range(total // piece)]
    return sum(p.size for p in pieces) * 8


def test_a_fresh_allocation_is_counted():
    _, mem = memory.measure(lambda: float(np.ones(64 * MB // 8).sum()))
    assert mem["extra_rss_bytes"] >= 0.9 * 64 * MB
    assert mem["peak_rss_bytes"] >= mem["extra_rss_bytes"]


def _freed_below_a_pin(total=96 * MB, piece=32 * 1024):
    """Heap memory freed below a live block, which the allocator keeps resident (returns the pin)."""
    pieces = [np.ones(piece // 8) for _ in range(total // piece)]
    pin = np.ones(piece // 8)
    del pieces
    return pin


def test_work_that_reuses_freed_heap_memory_is_counted_after_trim():
    pin = _freed_below_a_pin()
    memory.trim()
    _, mem = memory.measure(_heap_work)
    assert mem["extra_rss_bytes"] >= 0.8 * 96 * MB
    del pin
