"""The niceness of job processes and of the local Dask workers (``OHRC_JOB_NICE``): they
share the machine with the API, which keeps answering quickly while a job takes every core.
"""

from __future__ import annotations

import os
from pathlib import Path


def lower_priority(nice: int) -> None:
    """Set the niceness of this process's threads to ``nice`` (Linux keeps one per thread;
    threads started later inherit it). Absolute, so calling it twice changes nothing; a
    priority already lower is kept (raising it would need privileges)."""
    if not hasattr(os, "setpriority"):
        return
    tasks = Path("/proc/self/task")
    threads = [int(name) for name in os.listdir(tasks)] if tasks.is_dir() else [0]
    for thread in threads:
        try:
            current = os.getpriority(os.PRIO_PROCESS, thread)
            os.setpriority(os.PRIO_PROCESS, thread, max(nice, current))
        except ProcessLookupError:  # the thread ended meanwhile
            continue
