"""The allocator's thresholds (``pipeline.allocator``), seen in the page faults of a fresh
process: an array freed and allocated again at the same size is faulted in anew with
glibc's own thresholds, and taken from the heap already in memory once they are set."""

from __future__ import annotations

import subprocess
import sys

from pipeline.allocator import MMAP_THRESHOLD_BYTES

PROBE = """
import resource, sys
import numpy as np
if sys.argv[1] == "tuned":
    from pipeline.allocator import tune_allocator
    assert tune_allocator()
size = {size}
np.ones(size // 8)  # allocated, touched and freed
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
again = np.ones(size // 8)
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def refaulted_pages(mode: str, size: int) -> int:
    """Page faults of allocating and filling ``size`` bytes again, in a new process."""
    code = PROBE.format(size=size)
    done = subprocess.run(
        [sys.executable, "-c", code, mode], capture_output=True, text=True, check=True
    )
    return int(done.stdout.split()[-1])


def test_a_freed_array_is_reused_without_page_faults_once_tuned() -> None:
    size = 16 * 2**20
    huge_pages = size // 2**21  # the fewest faults a fresh mapping takes (2 MB pages)
    assert size < MMAP_THRESHOLD_BYTES
    assert refaulted_pages("default", size) >= huge_pages  # mapped afresh (500 seen here)
    assert refaulted_pages("tuned", size) < huge_pages  # the heap's pages, in memory (0)
