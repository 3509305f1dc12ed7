"""glibc's allocator set for the pipeline's large numpy temporaries (docs/architecture.md,
Tiles): ``tune_allocator``, called by every process that runs stages or tiles.

By default glibc maps an allocation at or above its mmap threshold afresh, and that
threshold only follows the largest block freed so far; a new mapping is faulted in page by
page, and a page fault costs about 4.5 us on this project's 2-core host (a 17.5 MB census
array: 20 ms of faults against 4.8 ms of work, 2026-12-25). The pipeline allocates and
frees arrays of tens of MB all the time (a tile's chips, costs, positions), so it takes
them from the heap instead, up to ``MMAP_THRESHOLD_BYTES``, and keeps up to
``TRIM_THRESHOLD_BYTES`` of freed heap for the next ones rather than returning it to the
system. One stereo tile of the strip preset in one process: 2.03 s against 2.41 s
(medians of six processes each, in turns), 92 000 against 250 000 page faults in a
process, 10-60 MB more peak memory. A Dask worker's peak on the strip preset's tiles is
1.5-1.6 GB, as with glibc's own thresholds (1.1 GB with Dask's, which were slower: the
README's Performance section), and its resident memory stays near that peak between jobs.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
"""glibc's ``mallopt`` parameters (malloc.h)."""
MMAP_THRESHOLD_BYTES = 32 * 2**20
"""Allocations below this come from the heap: glibc's largest mmap threshold on 64-bit."""
TRIM_THRESHOLD_BYTES = 2**30
"""Freed heap kept for reuse before glibc returns its top to the system."""


@functools.cache
def tune_allocator() -> bool:
    """Set this process's allocator thresholds (once); False where the C library is not
    glibc (no ``mallopt``): the thresholds there stay the library's own."""
    name = ctypes.util.find_library("c")
    mallopt = getattr(ctypes.CDLL(name), "mallopt", None) if name else None
    if mallopt is None:
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(
        mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)
    )
