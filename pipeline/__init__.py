"""OHRC DEM Studio processing pipeline: products, cameras, stereo stages, synthetic archives.

This package never imports ``server``.

Importing it bounds GDAL's block cache (``GDAL_CACHEMAX``, read by GDAL at its first raster
operation) to ``GDAL_CACHE_MB`` unless the environment sets it: GDAL's default, 5 % of the
machine's memory (1.2 GB on 24 GB), let the cache of the COGs a job writes grow with the
window, so that a job process's peak memory rose with the DEM's size (measured with
``ohrc bench scale``); the rasters are written and read by blocks in order, which a small
cache serves as fast. Dask workers started afterwards inherit the setting.

It also gives numba's cache of compiled kernels a folder of this version of the package's
own (``numba_cache_dir``) unless the environment sets ``NUMBA_CACHE_DIR``. numba keeps a
kernel's compiled code until the file that defines it changes, not the files of the
functions it calls from other modules (numba/numba pull requests 8396 and 9563 would have
extended its cache invalidation to those, and were not merged): MGM's kernels inline the
vector steps of ``pipeline.matching.simd``, so after an upgrade that changed those alone a
cache next to the sources would run the old steps in every process that found them there
and the new ones in a process that compiled afresh.
"""

import hashlib
import os
import sys
import tempfile
from pathlib import Path

GDAL_CACHE_MB = 256
os.environ.setdefault("GDAL_CACHEMAX", str(GDAL_CACHE_MB))


PACKAGE = Path(__file__).resolve().parent


def numba_cache_dir(root: Path = PACKAGE) -> Path:
    """The folder of numba's compiled kernels for the package at ``root`` (this one): named
    by a digest of every source file under it, in the user's cache folder
    (``XDG_CACHE_HOME``, else ``~/.cache``), or the temporary folder where that cannot be
    written. Folders of other versions are left as they are (a few MB each; delete them
    when no job runs)."""
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    version = digest.hexdigest()[:16]
    home = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    for base in (home, Path(tempfile.gettempdir())):
        folder = base / "ohrc-dem-studio" / "numba" / version
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(folder, os.W_OK):
            return folder
    return folder


if "NUMBA_CACHE_DIR" not in os.environ:
    os.environ["NUMBA_CACHE_DIR"] = str(numba_cache_dir())
    if "numba" in sys.modules:  # imported before this package: its settings were read then
        sys.modules["numba"].config.CACHE_DIR = os.environ["NUMBA_CACHE_DIR"]
