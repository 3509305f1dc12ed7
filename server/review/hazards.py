"""Landing-site hazards of a review DEM (``pipeline.geometry.hazards``): the fits of each
lander baseline and the combined hazard map, cached per DEM file version and parameters;
their figures, the hazard map as a PNG overlay in the DEM's extent, and GeoTIFF exports
(hazard codes, or one baseline's slope or roughness) on the DEM's grid.

Colours of the overlay (RGBA): safe green, slope orange, roughness red, both magenta,
no height transparent; each class also has a name in the legend (``CLASSES``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from pipeline.formats.raster import Grid, read_dem, write_cog, write_dem
from pipeline.geometry.hazards import (
    NO_DATA,
    Ellipse,
    PlaneFit,
    ellipse_figures,
    fit_figures,
    hazard_fractions,
    hazard_map,
    plane_fit,
)
from server.catalog.tiling import encode_png
from server.review.rasters import FileVersion, ReviewError

MAX_CELLS = 40_000_000
"""Largest DEM analysed in one request (cells): about 3 GB of working arrays."""
MAX_BASELINES = 4
CLASSES = (
    (0, "safe", (46, 160, 67, 110)),
    (1, "slope above the threshold", (255, 152, 0, 220)),
    (2, "roughness above the threshold", (229, 57, 53, 220)),
    (3, "slope and roughness", (216, 27, 196, 230)),
)
EXPORT_LAYERS = ("hazard", "slope", "roughness")


@dataclass(frozen=True)
class HazardParameters:
    """Lander baselines (m), the slope (deg) and roughness (m) thresholds."""

    baselines_m: tuple[float, ...] = (2.0, 5.0)
    max_slope_deg: float = 15.0
    max_roughness_m: float = 0.3

    def check(self) -> None:
        if not 1 <= len(self.baselines_m) <= MAX_BASELINES:
            raise ReviewError(f"give 1 to {MAX_BASELINES} lander baselines (m)")
        if not (0 < self.max_slope_deg < 90 and self.max_roughness_m > 0):
            raise ReviewError(
                "the slope threshold must lie in 0..90 deg and the roughness one be positive (m)"
            )


@dataclass(frozen=True)
class Hazards:
    """A DEM's grid, its fits (one per baseline) and the combined hazard codes."""

    grid: Grid
    fits: tuple[PlaneFit, ...]
    codes: np.ndarray
    parameters: HazardParameters


def analyse(path: Path, parameters: HazardParameters) -> Hazards:
    """The hazards of the DEM at ``path`` (cached per file version and parameters)."""
    parameters.check()
    return _analyse(FileVersion.of(path), parameters)


@lru_cache(maxsize=4)
def _analyse(version: FileVersion, parameters: HazardParameters) -> Hazards:
    heights, grid = read_dem(version.path)
    if heights.size > MAX_CELLS:
        raise ReviewError(
            f"the DEM has {heights.size} cells, more than the {MAX_CELLS} a hazard map is "
            "computed for here: review a cropped or coarser DEM"
        )
    fits = tuple(plane_fit(heights, grid.posting_m, b) for b in parameters.baselines_m)
    codes = hazard_map(list(fits), parameters.max_slope_deg, parameters.max_roughness_m)
    return Hazards(grid, fits, codes, parameters)


def figures(hazards: Hazards, ellipse: Ellipse | None) -> dict:
    """Each baseline's slope and roughness figures, the shares of the hazard classes and,
    given a landing ellipse, its safe share."""
    rows, cols = hazards.grid.shape
    left, top = hazards.grid.transform.c, hazards.grid.transform.f
    posting = hazards.grid.posting_m
    return {
        "baselines": [fit_figures(fit) for fit in hazards.fits],
        "max_slope_deg": hazards.parameters.max_slope_deg,
        "max_roughness_m": hazards.parameters.max_roughness_m,
        "fractions": hazard_fractions(hazards.codes),
        "ellipse": _ellipse(hazards, ellipse) if ellipse else None,
        "extent": [left, top - rows * posting, left + cols * posting, top],
        "classes": [
            {"code": code, "name": name, "rgba": list(rgba)} for code, name, rgba in CLASSES
        ],
    }


def _ellipse(hazards: Hazards, ellipse: Ellipse) -> dict:
    x, y = hazards.grid.centres()
    return ellipse_figures(hazards.codes, x, y, ellipse)


def overlay_png(hazards: Hazards) -> bytes:
    """The hazard map as an RGBA PNG (one pixel a cell, no height transparent)."""
    rgba = np.zeros((*hazards.codes.shape, 4), np.uint8)
    for code, _, colour in CLASSES:
        rgba[hazards.codes == code] = colour
    rgba[hazards.codes == NO_DATA] = 0
    return encode_png(rgba[..., [2, 1, 0, 3]])  # OpenCV's BGRA


def export_geotiff(hazards: Hazards, layer: str, baseline_m: float | None, path: Path) -> None:
    """A GeoTIFF on the DEM's grid: the hazard codes (uint8, 255 no data), or the slope
    (deg) or roughness (m) of the baseline ``baseline_m`` (default the first)."""
    if layer == "hazard":
        write_cog(hazards.codes, hazards.grid.transform, hazards.grid.crs, path, NO_DATA)
        return
    fit = _fit_of(hazards, baseline_m)
    write_dem(fit.slope_deg if layer == "slope" else fit.roughness_m, hazards.grid, path)


def _fit_of(hazards: Hazards, baseline_m: float | None) -> PlaneFit:
    if baseline_m is None:
        return hazards.fits[0]
    for fit in hazards.fits:
        if abs(fit.baseline_m - baseline_m) < 1e-9:
            return fit
    listed = ", ".join(f"{fit.baseline_m:g}" for fit in hazards.fits)
    raise ReviewError(f"no {baseline_m:g} m baseline among the ones asked for ({listed} m)")
