"""What the DEM stages (grid onwards) share: the rasters a DEM stage folder holds beside
``dem.tif`` (``AUX_RASTERS``), copied on unchanged by a stage that leaves them as they are
(``pass_through``), and the job's reference DTM, checked (``reference_of``).
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from pipeline.fileio import atomic_path
from pipeline.formats.dtm import read_dtm_info

FIT_CELLS = 16_000_000
"""DEM cells a stage estimates from (align's fit, offset's bias, their residuals): a larger
DEM (a whole overlap) is averaged onto a coarser grid of about as many cells
(``pipeline.formats.raster.read_dem``), so that memory does not grow with the window; what
the stages write is written in full, band by band."""
AUX_RASTERS = ("error.tif", "count.tif", "ortho.tif")
"""Rasters beside dem.tif that stages from align on pass through or regrid likewise."""


def pass_through(
    source: Path, out: Path, names: tuple[str, ...] = ("dem.tif", *AUX_RASTERS)
) -> None:
    """Copy the named rasters a stage folder has (by default dem.tif and ``AUX_RASTERS``)
    unchanged into ``out``."""
    for name in names:
        if (source / name).is_file():
            with atomic_path(out / name) as temporary:
                shutil.copyfile(source / name, temporary)


def reference_of(spec: dict[str, Any]) -> Path | None:
    """The job's reference DTM, checked to be a readable GeoTIFF in a metric lunar CRS
    (pipeline.formats.dtm raises DtmError naming the file otherwise); None when the job has
    none."""
    path = spec.get("reference_dtm")
    if not path:
        return None
    read_dtm_info(path)
    return Path(path)
