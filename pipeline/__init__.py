"""OHRC DEM Studio processing pipeline: products, cameras, stereo stages, synthetic archives.

This package never imports ``server``.

Importing it bounds GDAL's block cache (``GDAL_CACHEMAX``, read by GDAL at its first raster
operation) to ``GDAL_CACHE_MB`` unless the environment sets it: GDAL's default, 5 % of the
machine's memory (1.2 GB on 24 GB), let the cache of the COGs a job writes grow with the
window, so that a job process's peak memory rose with the DEM's size (measured with
``ohrc bench scale``); the rasters are written and read by blocks in order, which a small
cache serves as fast. Dask workers started afterwards inherit the setting.
"""

import os

GDAL_CACHE_MB = 256
os.environ.setdefault("GDAL_CACHEMAX", str(GDAL_CACHE_MB))
