"""Rasters kept open for reading: each request thread keeps its last ``OPEN_PER_THREAD``
datasets open, per file version, so that tiles of one raster neither re-open the file nor
decode its header and blocks again (GDAL keeps the decoded blocks of an open dataset).

A file version is its path, modification time (ns), size, device and inode: a raster
rewritten (a stage run again, a pyramid rebuilt and renamed over the old one) or replaced
by a link is a new version, opened anew. A dataset is opened through a descriptor: the
file is opened once, the descriptor's real path (``/proc/self/fd``, Linux) checked inside
the given folders, and GDAL reads that same descriptor's file, so a link swapped in
between the check and the read is never followed. Datasets are never shared between
threads (rasterio's are not thread-safe).
"""

from __future__ import annotations

import hashlib
import os
import threading
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import rasterio

from server.core.file_access import check_descriptor, opened_inside

OPEN_PER_THREAD = 8
"""Rasters each request thread keeps open (with GDAL's cache of their decoded blocks)."""
_open = threading.local()


@dataclass(frozen=True)
class FileVersion:
    """One version of a file: its path, modification time (ns), size (bytes), device and
    inode (the file a link leads to is another version)."""

    path: str
    mtime_ns: int
    size: int
    device: int = 0
    inode: int = 0

    @classmethod
    def of(cls, path: Path | str) -> FileVersion:
        return cls.of_stat(path, os.stat(path))

    @classmethod
    def of_stat(cls, path: Path | str, stat: os.stat_result) -> FileVersion:
        return cls(str(path), stat.st_mtime_ns, stat.st_size, stat.st_dev, stat.st_ino)

    @property
    def tag(self) -> str:
        """A short hash that changes with the version (for HTTP ETags)."""
        text = f"{self.path}\0{self.mtime_ns}\0{self.size}\0{self.device}\0{self.inode}"
        return hashlib.sha1(text.encode("utf-8", "surrogateescape")).hexdigest()[:16]


class _Opened:
    """A dataset, the descriptor GDAL reads it through and the version it holds."""

    def __init__(self, path: Path | str, roots: Sequence[Path] | None, kind: str) -> None:
        self.descriptor = opened_inside(path, roots, kind)
        self.version = FileVersion.of_stat(path, os.fstat(self.descriptor))
        try:
            self.dataset = rasterio.open(f"/proc/self/fd/{self.descriptor}")
        except BaseException:
            os.close(self.descriptor)
            raise

    def close(self) -> None:
        self.dataset.close()
        os.close(self.descriptor)


def open_raster(
    path: Path | str, roots: Sequence[Path] | None = None, kind: str = "raster"
) -> rasterio.DatasetReader:
    """The raster open for reading in this thread, kept open per file version (the last
    OPEN_PER_THREAD of them). With ``roots``, FileRefused unless the opened file's real
    path lies inside one of them (``server.core.file_access.opened_inside``; a dataset
    kept open is checked again by its descriptor)."""
    version = FileVersion.of(path)
    cache: OrderedDict[FileVersion, _Opened] = getattr(_open, "datasets", None) or OrderedDict()
    _open.datasets = cache
    opened = cache.get(version)
    if opened is not None:
        if roots is not None:
            check_descriptor(opened.descriptor, path, roots, kind)
        cache.move_to_end(version)
        return opened.dataset
    opened = _Opened(path, roots, kind)
    for old in [v for v in cache if v.path == version.path]:  # replaced since: let it go
        cache.pop(old).close()
    cache[opened.version] = opened
    while len(cache) > OPEN_PER_THREAD:
        cache.popitem(last=False)[1].close()
    return opened.dataset
