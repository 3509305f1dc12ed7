"""DEM rasters: one grid description, reading with NaN for no-data, resampling a reference
DTM onto a DEM's grid, writing Cloud Optimised GeoTIFFs, and hillshades.

Conventions: heights are metres above the 1737.4 km sphere; in memory, no-data is NaN
(float64); on disk, DEMs are float32 with ``NODATA`` (the value LRO NAC DTMs use). A grid's
affine transform maps (column, row) of a cell's upper-left corner to map metres, so the
centre of cell (row, col) is ``transform @ (col + 0.5, row + 0.5)``.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import rasterio
import rasterio.shutil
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


def read_dem(path: Path | str, max_cells: int | None = None) -> tuple[np.ndarray, Grid]:
    """A one-band DEM as float64 with NaN for no-data (and for non-finite values), and its
    grid. With ``max_cells``, a larger DEM is read averaged over k x k cells (from its
    overviews when it has them) into a grid of at most that many cells."""
    with rasterio.open(path) as src:
        factor = 1
        if max_cells and src.width * src.height > max_cells:
            factor = int(np.ceil(np.sqrt(src.width * src.height / max_cells)))
        shape = (max(1, src.height // factor), max(1, src.width // factor))
        data = src.read(1, masked=True, out_shape=shape, resampling=Resampling.average)
        data = data.astype(np.float64).filled(np.nan)
        transform = src.transform @ Affine.scale(src.width / shape[1], src.height / shape[0])
        grid = Grid(transform, shape, src.crs.to_wkt())
    data[~np.isfinite(data)] = np.nan
    return data, grid


BAND_CELLS = 4_000_000
"""Cells of a DEM a band-by-band pass reads at a time (``band_grids``)."""


def band_grids(grid: Grid, cells: int | None = None) -> Iterator[tuple[int, Grid]]:
    """The grid cut into bands of whole rows of about ``cells`` cells (default
    ``BAND_CELLS``): (first row, the band's own grid)."""
    rows = max(1, (cells or BAND_CELLS) // grid.shape[1])
    for row in range(0, grid.shape[0], rows):
        height = min(rows, grid.shape[0] - row)
        yield (
            row,
            Grid(grid.transform @ Affine.translation(0, row), (height, grid.shape[1]), grid.crs),
        )


def read_dem_rows(path: Path | str, row: int, rows: int) -> np.ndarray:
    """Rows ``row`` .. ``row + rows`` of a one-band DEM, float64 with NaN for no-data."""
    with rasterio.open(path) as src:
        data = src.read(1, masked=True, window=((row, row + rows), (0, src.width)))
    data = data.astype(np.float64).filled(np.nan)
    data[~np.isfinite(data)] = np.nan
    return data


def dem_bands(path: Path | str) -> Iterator[tuple[int, Grid, np.ndarray]]:
    """A one-band DEM band by band (``band_grids``): (first row, the band's grid, its
    heights as ``read_dem_rows`` gives them)."""
    for row, band in band_grids(Grid.of(path)):
        yield row, band, read_dem_rows(path, row, band.shape[0])


def dem_values(heights: np.ndarray) -> np.ndarray:
    """Heights (NaN = no data) as written to DEM files: float32 with ``NODATA``."""
    return np.where(np.isfinite(heights), heights, NODATA).astype(np.float32)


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
    """A one-band Cloud Optimised GeoTIFF of an array in memory (``CogWriter``)."""
    with CogWriter(path, array.shape, array.dtype.name, transform, crs, nodata) as writer:
        writer.write(0, array)


class CogWriter:
    """A one-band Cloud Optimised GeoTIFF written by bands of rows, so that no more than a
    band is ever in memory: the rows go into a tiled GeoTIFF beside ``path``, which GDAL's
    COG driver then copies (ZSTD, overviews by averaging, which keeps no-data out of them)
    to ``path`` atomically when the block ends without error. A CRS on the unnamed lunar
    sphere is written as the IAU 2015 Moon (``pipeline.geometry.geodesy.moon_crs``)."""

    def __init__(
        self,
        path: Path,
        shape: tuple[int, int],
        dtype: str,
        transform: Affine,
        crs: str,
        nodata: float | None,
    ) -> None:
        self.path = Path(path)
        self.rows = self.path.with_name(f".{self.path.name}.{os.getpid()}.rows.tif")
        self.profile = dict(
            width=shape[1],
            height=shape[0],
            count=1,
            dtype=dtype,
            crs=moon_crs(crs),
            transform=transform,
            nodata=nodata,
        )

    def __enter__(self) -> CogWriter:
        self.dataset = rasterio.open(
            self.rows,
            "w",
            driver="GTiff",
            tiled=True,
            blockxsize=256,
            blockysize=256,
            BIGTIFF="IF_SAFER",
            **self.profile,
        )
        return self

    def write(self, row: int, band: np.ndarray) -> None:
        """Rows ``row`` .. ``row + len(band)`` of the raster."""
        window = ((row, row + band.shape[0]), (0, band.shape[1]))
        self.dataset.write(band, 1, window=window)

    def __exit__(self, kind, value, traceback) -> None:  # noqa: ANN001
        self.dataset.close()
        try:
            if kind is None:
                with atomic_path(self.path) as temporary:
                    rasterio.shutil.copy(
                        self.rows,
                        temporary,
                        driver="COG",
                        compress="zstd",
                        level=1,
                        blocksize=256,
                        overview_resampling="average",
                        BIGTIFF="IF_SAFER",
                    )
        finally:
            self.rows.unlink(missing_ok=True)


def write_dem(heights: np.ndarray, grid: Grid, path: Path) -> None:
    """A DEM (NaN = no-data in memory) as a float32 COG with ``NODATA``, atomically."""
    write_cog(dem_values(heights), grid.transform, grid.crs, Path(path), NODATA)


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
    """A DEM's footprint: the convex hull of its valid cells (``Footprint``) as a mask."""
    return Footprint.of(valid).mask(0, valid)


class Footprint:
    """The convex hull of a DEM's valid cells, gathered band by band: each band's first and
    last valid cell of every row (cell indices: column, row of the whole grid) are folded
    into the hull so far (OpenCV's ``convexHull``). A cell is inside when its index lies in
    the closed hull (exact integer arithmetic, ``spans``), or is valid itself."""

    def __init__(self) -> None:
        self.vertices = np.empty((0, 2), np.int64)

    @classmethod
    def of(cls, valid: np.ndarray) -> Footprint:
        """The footprint of a whole validity mask."""
        footprint = cls()
        footprint.add(0, valid)
        return footprint

    def add(self, row: int, valid: np.ndarray) -> None:
        """Fold in the valid cells of the band whose first row is ``row`` (bool, rows x
        the grid's columns)."""
        rows = np.flatnonzero(valid.any(axis=1))
        if rows.size == 0:
            return
        first = valid[rows].argmax(axis=1)
        last = valid.shape[1] - 1 - valid[rows, ::-1].argmax(axis=1)
        ends = np.concatenate([np.column_stack([first, rows]), np.column_stack([last, rows])])
        points = np.concatenate([self.vertices, ends + (0, row)]).astype(np.int32)
        self.vertices = cv2.convexHull(points)[:, 0, :].astype(np.int64)

    def spans(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(first, last) column inside the hull on each of ``rows`` (grid rows); first >
        last where the row misses it."""
        rows = np.asarray(rows, np.int64)[:, None]
        first = np.full(rows.shape[0], np.iinfo(np.int64).max)
        last = np.full(rows.shape[0], np.iinfo(np.int64).min)
        if len(self.vertices) == 0:
            return first, last
        a, b = self.vertices, np.roll(self.vertices, -1, axis=0)
        up = (a[:, 1] <= b[:, 1])[:, None]
        low, high = np.where(up, a, b), np.where(up, b, a)
        dy = high[:, 1] - low[:, 1]
        on = (rows >= low[:, 1]) & (rows <= high[:, 1])
        flat = dy == 0
        numerator = low[:, 0] * dy + (rows - low[:, 1]) * (high[:, 0] - low[:, 0])
        step = np.where(flat, 1, dy)
        left = np.where(flat, np.minimum(low[:, 0], high[:, 0]), -(-numerator // step))
        right = np.where(flat, np.maximum(low[:, 0], high[:, 0]), numerator // step)
        first = np.where(on, left, first[:, None]).min(axis=1)
        last = np.where(on, right, last[:, None]).max(axis=1)
        return first, last

    def mask(self, row: int, valid: np.ndarray) -> np.ndarray:
        """The footprint over the band whose first row is ``row`` with validity ``valid``."""
        first, last = self.spans(np.arange(row, row + valid.shape[0]))
        cols = np.arange(valid.shape[1])
        return ((cols >= first[:, None]) & (cols <= last[:, None])) | valid
