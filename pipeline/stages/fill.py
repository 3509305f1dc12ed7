"""Stage fill: the voids of the aligned, bias-corrected OHRC DEM filled from the NAC DTM.

The NAC DTM (spec ``reference_dtm``, any lunar CRS) is resampled bilinearly onto the OHRC
grid (pipeline.formats.raster.resample_onto: a cell takes the NAC value at its centre, NaN where
any of the four surrounding NAC cells is void or outside). Every cell the OHRC DEM leaves
empty takes that value. Outputs in ``80-fill/``:

- ``dem.tif``: the filled DEM (float32 COG, metres above the 1737.4 km sphere, NODATA);
- ``source.tif``: uint8 COG, 1 = OHRC, 2 = NAC, 0 = empty (also its declared no-data).

Without a reference DTM the DEM passes through unchanged (source 1 or 0) and the figures
say the stage was skipped.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline.formats.raster import Grid, read_dem, resample_onto, write_cog, write_dem
from pipeline.stage import StageContext
from pipeline.stages.dems import reference_of

SOURCE_EMPTY, SOURCE_OHRC, SOURCE_NAC = 0, 1, 2
"""Values of ``source.tif`` (0 is also its no-data value)."""


def fill_voids(dem: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(filled heights, source codes) of a DEM (NaN = void) and a reference on its grid."""
    ohrc = np.isfinite(dem)
    nac = ~ohrc & np.isfinite(reference)
    source = np.where(ohrc, SOURCE_OHRC, np.where(nac, SOURCE_NAC, SOURCE_EMPTY)).astype(np.uint8)
    return np.where(ohrc, dem, reference), source


def source_fractions(source: np.ndarray) -> dict[str, float]:
    """Shares (0..1) of the grid's cells by source."""
    return {
        "ohrc_fraction": float((source == SOURCE_OHRC).mean()),
        "nac_fraction": float((source == SOURCE_NAC).mean()),
        "empty_fraction": float((source == SOURCE_EMPTY).mean()),
    }


def fill(dem_path: Path, reference: Path | None, out: Path) -> dict[str, Any]:
    """Write ``out/dem.tif`` and ``out/source.tif`` from a DEM and an optional reference
    DTM; return the figures (fractions of each source, and what was done)."""
    heights, grid = read_dem(dem_path)
    if reference is None:
        nac = np.full(grid.shape, np.nan)
    else:
        nac = resample_onto(reference, grid)
    filled, source = fill_voids(heights, nac)
    write_dem(filled, grid, out / "dem.tif")
    write_source(source, grid, out / "source.tif")
    figures: dict[str, Any] = {"cells": int(source.size), **source_fractions(source)}
    warnings = []
    if reference is None:
        figures["skipped"] = "no reference_dtm: the DEM passes through unfilled"
    else:
        figures["reference_dtm"] = str(reference)
        voids = int((~np.isfinite(heights)).sum())
        figures["voids_filled_fraction"] = (
            float((source == SOURCE_NAC).sum() / voids) if voids else 1.0
        )
        if not np.isfinite(nac).any():
            warnings.append(
                f"the reference DTM {reference} has no valid cell over the DEM's "
                "grid: no void was filled"
            )
    figures["warnings"] = warnings
    return figures


def write_source(source: np.ndarray, grid: Grid, path: Path) -> None:
    """A uint8 source raster (codes of this module, 0 = empty = no-data) as a COG."""
    write_cog(source.astype(np.uint8), grid.transform, grid.crs, Path(path), SOURCE_EMPTY)


def run(context: StageContext) -> dict[str, Any]:
    """The fill stage: ``offset``'s dem.tif filled from the spec's reference DTM."""
    return fill(context.inputs["offset"] / "dem.tif", reference_of(context.spec), context.out)
