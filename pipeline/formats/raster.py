"""DEM rasters: one grid description, reading with NaN for no-data, resampling a reference
DTM onto a DEM's grid, writing Cloud Optimised GeoTIFFs, and hillshades.

Conventions: heights are metres above the 1737.4 km sphere; in memory, no-data is NaN
(float64); on disk, DEMs are float32 with ``NODATA`` (the value LRO NAC DTMs use). A grid's
affine transform maps (column, row) of a cell's upper-left corner to map metres, so the
centre of cell (row, col) is ``transform @ (col + 0.5, row + 0.5)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import rasterio
from affine import Affine
from rasterio.crs import CRS
from rasterio.warp import Resampling, reproject

from pipeline.fileio import atomic_path
from pipeline.geometry.geodesy import moon_crs

NODATA = -3.4028226550889045e38
"""The no-data value written into DEM GeoTIFFs (as LRO NAC DTMs)."""


@dataclass(frozen=True)
class Grid:
    """A north-up raster grid: affine transform (map metres), shape (rows, cols), CRS."""

    transform: Affine
    shape: tuple[int, int]
    crs: str

    @classmethod
    def of(cls, path: Path | str) -> Grid:
        """The grid of a GeoTIFF on disk."""
        with rasterio.open(path) as src:
            return cls(src.transform, (src.height, src.width), src.crs.to_wkt())

    @property
    def posting_m(self) -> float:
        """The cell size in metres (the x size; grids here have square cells)."""
        return float(abs(self.transform.a))

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Map coordinates (x, y) of every cell centre, each of ``shape``."""
        rows, cols = np.mgrid[0 : self.shape[0], 0 : self.shape[1]]
        x, y = self.transform @ (cols + 0.5, rows + 0.5)
        return np.asarray(x), np.asarray(y)

    def same_crs(self, other: Grid) -> bool:
        """True when both grids are in the same projection."""
        return CRS.from_user_input(self.crs) == CRS.from_user_input(other.crs)


def read_dem(path: Path | str) -> tuple[np.ndarray, Grid]:
    """A one-band DEM as float64 with NaN for no-data (and for non-finite values), and its
    grid. For rasters larger than memory, read windows with rasterio instead."""
    with rasterio.open(path) as src:
        data = src.read(1, masked=True).astype(np.float64).filled(np.nan)
        grid = Grid(src.transform, (src.height, src.width), src.crs.to_wkt())
    data[~np.isfinite(data)] = np.nan
    return data, grid


def resample_onto(
    path: Path | str, grid: Grid, resampling: Resampling = Resampling.bilinear
) -> np.ndarray:
    """The first band of a raster reprojected onto ``grid`` (float64, NaN where the source
    has no data or does not reach). Bilinear by default; use ``Resampling.average`` to
    average a finer raster down to a coarser grid."""
    out = np.full(grid.shape, np.nan, dtype=np.float64)
    with rasterio.open(path) as src:
        source = rasterio.band(src, 1)
        reproject(
            source,
            out,
            dst_transform=grid.transform,
            dst_crs=grid.crs,
            dst_nodata=np.nan,
            resampling=resampling,
            src_nodata=src.nodata if src.nodata is not None else np.nan,
        )
    out[~np.isfinite(out)] = np.nan
    return out


def write_cog(
    array: np.ndarray, transform: Affine, crs: str, path: Path, nodata: float | None
) -> None:
    """A one-band Cloud Optimised GeoTIFF (GDAL's COG driver, ZSTD, overviews by averaging,
    which keeps no-data out of them), written atomically; a CRS on the unnamed lunar sphere
    is written as the IAU 2015 Moon (``pipeline.geometry.geodesy.moon_crs``)."""
    profile = dict(
        driver="COG",
        width=array.shape[1],
        height=array.shape[0],
        count=1,
        dtype=array.dtype.name,
        crs=moon_crs(crs),
        transform=transform,
        nodata=nodata,
        compress="zstd",
        level=1,
        blocksize=256,
        overview_resampling="average",
    )
    with atomic_path(path) as temporary:
        with rasterio.open(temporary, "w", **profile) as dst:
            dst.write(array, 1)


def write_dem(heights: np.ndarray, grid: Grid, path: Path) -> None:
    """A DEM (NaN = no-data in memory) as a float32 COG with ``NODATA``, atomically."""
    data = np.where(np.isfinite(heights), heights, NODATA).astype(np.float32)
    write_cog(data, grid.transform, grid.crs, Path(path), NODATA)


def gradients(heights: np.ndarray, posting_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Height gradients (dz/d east, dz/d north), dimensionless, by central differences on a
    north-up grid whose rows run south (NaN beside no-data)."""
    dz_drow, dz_dx = np.gradient(heights, posting_m)
    return dz_dx, -dz_drow


def slope_deg(heights: np.ndarray, posting_m: float) -> np.ndarray:
    """Slope angle (degrees) from the central-difference gradients; NaN where undefined."""
    east, north = gradients(heights, posting_m)
    return np.degrees(np.arctan(np.hypot(east, north)))


def hillshade(
    heights: np.ndarray, posting_m: float, azimuth_deg: float = 315.0, altitude_deg: float = 45.0
) -> np.ndarray:
    """Lambertian hillshade in 0..1 (NaN where the slope is undefined), GDAL's convention:
    azimuth clockwise from north (map up), sun altitude above the horizon; rows run south."""
    dz_dx, dz_dy = gradients(heights, posting_m)
    azimuth = np.radians(azimuth_deg)
    altitude = np.radians(altitude_deg)
    sun = np.array(
        [np.sin(azimuth) * np.cos(altitude), np.cos(azimuth) * np.cos(altitude), np.sin(altitude)]
    )
    norm = np.sqrt(dz_dx**2 + dz_dy**2 + 1.0)
    shade = (-dz_dx * sun[0] - dz_dy * sun[1] + sun[2]) / norm
    return np.clip(shade, 0.0, 1.0)


def footprint_void_fraction(valid: np.ndarray, inside: np.ndarray | None = None) -> float:
    """The share of a DEM's footprint ``inside`` (default ``valid_footprint``) without a
    valid cell; 1 for an empty footprint."""
    inside = valid_footprint(valid) if inside is None else inside
    return float(1.0 - (valid & inside).sum() / inside.sum()) if inside.any() else 1.0


def valid_footprint(valid: np.ndarray) -> np.ndarray:
    """A DEM's footprint: the convex hull of its valid cells (cell centres) as a mask."""
    hull = np.zeros(valid.shape, np.uint8)
    rows, cols = np.nonzero(valid)
    if rows.size:
        points = np.column_stack([cols, rows]).astype(np.int32)
        cv2.fillConvexPoly(hull, cv2.convexHull(points), 1)
    return hull.astype(bool) | valid
