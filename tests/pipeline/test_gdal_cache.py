"""The pipeline bounds GDAL's block cache (``pipeline.GDAL_CACHE_MB``) unless the environment
sets ``GDAL_CACHEMAX``: checked in fresh interpreters, as GDAL itself reports its cache."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

REPORT = (
    "import pipeline, rasterio; from rasterio.env import get_gdal_config;"
    "print(get_gdal_config('GDAL_CACHEMAX'))"
)


@pytest.mark.parametrize(("given", "expected"), [(None, 256), ("64", 64)])
def test_gdal_cache_is_bounded_unless_set(given: str | None, expected: int):
    env = {k: v for k, v in os.environ.items() if k != "GDAL_CACHEMAX"}
    if given is not None:
        env["GDAL_CACHEMAX"] = given
    out = subprocess.run(
        [sys.executable, "-c", REPORT], env=env, capture_output=True, text=True, check=True
    )
    assert int(out.stdout) == expected * 2**20  # bytes, as GDAL reads it
