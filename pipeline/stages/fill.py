"""Stage fill: the voids of the aligned, bias-corrected OHRC DEM filled from the NAC DTM.

The NAC DTM (spec ``reference_dtm``, any lunar CRS) is resampled bilinearly onto the OHRC
grid (pipeline.formats.raster.resample_onto: a cell takes the NAC value at its centre, NaN where
any of the four surrounding NAC cells is void or outside). Every cell the OHRC DEM leaves
empty takes that value. The DEM is filled band by band, so memory does not grow with it.
Outputs in ``80-fill/``:

- ``dem.tif``: the filled DEM (float32 COG, metres above the 1737.4 km sphere, NODATA);
- ``source.tif``: uint8 COG, 1 = OHRC, 2 = NAC, 0 = empty (also its declared no-data).

Without a reference DTM the DEM passes through unchanged (source 1 or 0) and the figures
say the stage was skipped.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline.formats.raster import (
    NODATA,
    CogWriter,
    Grid,
    band_grids,
    dem_values,
    read_dem_rows,
    resample_onto,
)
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


def fill(dem_path: Path, reference: Path | None, out: Path) -> dict[str, Any]:
    """Write ``out/dem.tif`` and ``out/source.tif`` from a DEM and an optional reference
    DTM, band by band; return the figures (fractions of each source, and what was done)."""
    grid = Grid.of(dem_path)
    counts = np.zeros(3, np.int64)
    voids, nac_seen = 0, False
    with (
        CogWriter(out / "dem.tif", grid.shape, "float32", grid.transform, grid.crs, NODATA) as dem,
        CogWriter(
            out / "source.tif", grid.shape, "uint8", grid.transform, grid.crs, SOURCE_EMPTY
        ) as sources,
    ):
        for row, band in band_grids(grid):
            heights = read_dem_rows(dem_path, row, band.shape[0])
            nac = (
                np.full(band.shape, np.nan) if reference is None else resample_onto(reference, band)
            )
            filled, source = fill_voids(heights, nac)
            dem.write(row, dem_values(filled))
            sources.write(row, source)
            counts += np.bincount(source.ravel(), minlength=3)[:3]
            voids += int((~np.isfinite(heights)).sum())
            nac_seen = nac_seen or bool(np.isfinite(nac).any())
    cells = int(counts.sum())
    figures: dict[str, Any] = {
        "cells": cells,
        "ohrc_fraction": float(counts[SOURCE_OHRC] / cells),
        "nac_fraction": float(counts[SOURCE_NAC] / cells),
        "empty_fraction": float(counts[SOURCE_EMPTY] / cells),
    }
    warnings = []
    if reference is None:
        figures["skipped"] = "no reference_dtm: the DEM passes through unfilled"
    else:
        figures["reference_dtm"] = str(reference)
        figures["voids_filled_fraction"] = float(counts[SOURCE_NAC] / voids) if voids else 1.0
        if not nac_seen:
            warnings.append(
                f"the reference DTM {reference} has no valid cell over the DEM's "
                "grid: no void was filled"
            )
    figures["warnings"] = warnings
    return figures


def run(context: StageContext) -> dict[str, Any]:
    """The fill stage: ``offset``'s dem.tif filled from the spec's reference DTM."""
    return fill(context.inputs["offset"] / "dem.tif", reference_of(context.spec), context.out)
