"""Stage offset: the constant vertical bias left after alignment, removed (docs/architecture.md,
Stages).

The bias is the median of DEM minus reference (the NAC DTM resampled bilinearly onto the
DEM's grid) over stable terrain, the cells where the reference's slope is below
``MAX_SLOPE_DEG`` (steep walls carry the interpolation error of a coarse DTM). As a check,
the same median is taken along profile transects: the spec's ``transects`` (GeoJSON
LineStrings in lon/lat degrees, 0..360 east: pipeline.geometry.profile.transect_vertices), or, when
absent, two lines across the relief through the centre of the DEM's valid cells
(pipeline.geometry.profile.relief_transects). The corrected DEM is the input minus
the overlap's median, written band by band; a DEM larger than ``FIT_CELLS`` has its bias
estimated on its average onto a coarser grid. Heights are metres above the 1737.4 km sphere.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import OhrcError
from pipeline.formats.raster import (
    NODATA,
    CogWriter,
    Grid,
    band_grids,
    dem_values,
    read_dem,
    read_dem_rows,
    resample_onto,
    slope_deg,
)
from pipeline.geometry.profile import (
    ProfileError,
    compare_along,
    relief_transects,
    transect_vertices,
)
from pipeline.geometry.stats import nmad
from pipeline.parameters import Parameter
from pipeline.stage import StageContext
from pipeline.stages.dems import AUX_RASTERS, FIT_CELLS, pass_through

MAX_SLOPE_DEG = 20.0
"""Cells where the reference is steeper than this are left out of the bias estimate."""
MIN_SAMPLES = 16
TRANSECTS = Parameter(
    "transects",
    "geojson",
    None,
    "GeoJSON lines (lon/lat) along which "
    "the offset and the profiles are measured; none: chosen across the relief",
)
PARAMETERS = (TRANSECTS,)
"""Fewest stable overlapping cells from which a bias is estimated."""


def stable_differences(heights: np.ndarray, reference: np.ndarray, posting_m: float) -> np.ndarray:
    """DEM minus reference at the cells where both hold a height and the reference's slope
    is below MAX_SLOPE_DEG (1-D, metres)."""
    slope = slope_deg(reference, posting_m)
    difference = heights - reference
    return difference[np.isfinite(difference) & (slope < MAX_SLOPE_DEG)]


def transect_figures(
    dem: Path, reference: Path | str, lines: list[tuple[str, np.ndarray]], grid: Grid
) -> list[dict[str, Any]]:
    """Median, NMAD, sample count and length of DEM minus reference along each line."""
    out = []
    for name, vertices in lines:
        try:
            profile = compare_along(dem, reference, vertices, grid.posting_m, grid.crs)
        except ProfileError as exc:
            raise OhrcError(f"transect {name}: {exc}") from exc
        figures = profile.figures()
        out.append(
            {
                "name": name,
                "length_m": figures["length_m"],
                "samples": figures["count"],
                "median_m": _finite(figures["median"]),
                "nmad_m": _finite(figures["nmad"]),
            }
        )
    return out


def _finite(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def shift_dem(source: Path, shift_m: float, out: Path) -> None:
    """Write the DEM ``source`` with ``shift_m`` added to every height, band by band."""
    grid = Grid.of(source)
    with CogWriter(out, grid.shape, "float32", grid.transform, grid.crs, NODATA) as writer:
        for row, band in band_grids(grid):
            writer.write(row, dem_values(read_dem_rows(source, row, band.shape[0]) + shift_m))


def run(context: StageContext) -> dict[str, Any]:
    """Stage offset: estimate and remove the constant vertical bias against
    ``reference_dtm``; without one, or without enough overlap, the DEM passes through."""
    source = context.inputs["align"]
    reference_path = context.spec.get("reference_dtm")
    if not reference_path:
        pass_through(source, context.out)
        return {"offset_m": 0.0, "skipped": "no reference_dtm in the job spec"}
    heights, grid = read_dem(source / "dem.tif", FIT_CELLS)
    differences = stable_differences(heights, resample_onto(reference_path, grid), grid.posting_m)
    if differences.size < MIN_SAMPLES:
        pass_through(source, context.out)
        return {
            "offset_m": 0.0,
            "skipped": f"the DEM and the reference DTM share only "
            f"{differences.size} cells of stable terrain",
        }
    offset = float(np.median(differences))
    transects = context.spec["transects"]
    lines = (
        transect_vertices(transects, grid.crs)
        if transects is not None
        else [
            (f"relief{k}", line)
            for k, line in enumerate(relief_transects(heights, grid.transform), start=1)
        ]
    )
    profiles = transect_figures(source / "dem.tif", reference_path, lines, grid)
    shift_dem(source / "dem.tif", -offset, context.out / "dem.tif")
    pass_through(source, context.out, AUX_RASTERS)
    medians = [p["median_m"] for p in profiles if p["median_m"] is not None]
    return {
        "offset_m": offset,
        "nmad_m": nmad(differences),
        "samples": int(differences.size),
        "max_slope_deg": MAX_SLOPE_DEG,
        "transect_offset_m": float(np.median(medians)) if medians else None,
        "transects": profiles,
        "transects_source": "spec" if transects is not None else "automatic",
    }
