"""Elevation profiles along polylines: sample points at a spacing, bilinear heights read by
windows, and the comparison of two rasters (OHRC DEM and NAC DTM) along the line.

Frames: polylines are given in the map coordinates (metres) of a CRS, or as lon/lat degrees
(0..360 east) and projected with pyproj. Raster values sit at cell centres: the centre of
cell (row, col) is ``transform @ (col + 0.5, row + 0.5)``. A sample whose four surrounding
centres are not all valid is a gap (NaN), never an extrapolation.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rasterio
from pyproj import Transformer
from rasterio.windows import Window

from pipeline.errors import OhrcError
from pipeline.stats import difference_stats


class ProfileError(OhrcError):
    """A polyline that cannot be sampled: too few vertices, zero length, off the raster."""


@dataclass(frozen=True)
class Samples:
    """Points along a polyline: distance from its start (m) and map coordinates (m)."""

    distance_m: np.ndarray
    x: np.ndarray
    y: np.ndarray


def sample_polyline(vertices: np.ndarray, spacing_m: float) -> Samples:
    """Points every ``spacing_m`` metres of arc length along the polyline (N x 2 map
    metres), from its first vertex to its last (always included)."""
    vertices = np.asarray(vertices, dtype=np.float64)
    if vertices.ndim != 2 or vertices.shape[0] < 2 or vertices.shape[1] != 2:
        raise ProfileError("a profile needs a line of at least two vertices (x, y)")
    if not spacing_m > 0:
        raise ProfileError(f"the sample spacing must be positive, got {spacing_m}")
    steps = np.hypot(*np.diff(vertices, axis=0).T)
    along = np.concatenate([[0.0], np.cumsum(steps)])
    if along[-1] == 0:
        raise ProfileError("the profile line has zero length")
    count = int(np.floor(along[-1] / spacing_m)) + 1
    distance = np.arange(count) * spacing_m
    if along[-1] - distance[-1] > 1e-9 * along[-1]:
        distance = np.append(distance, along[-1])
    x = np.interp(distance, along, vertices[:, 0])
    y = np.interp(distance, along, vertices[:, 1])
    return Samples(distance, x, y)


def lonlat_to_map(lon_deg: np.ndarray, lat_deg: np.ndarray, crs: str) -> np.ndarray:
    """Lon/lat degrees on the lunar sphere (0..360 east) to (x, y) metres of ``crs``."""
    transformer = Transformer.from_crs("+proj=longlat +R=1737400 +no_defs", crs, always_xy=True)
    lon = (np.asarray(lon_deg, dtype=np.float64) + 180.0) % 360.0 - 180.0
    x, y = transformer.transform(lon, np.asarray(lat_deg, dtype=np.float64))
    return np.column_stack([x, y])


def sample_raster(path: Path | str, x: np.ndarray, y: np.ndarray,
                  crs: str | None = None) -> np.ndarray:
    """Bilinear values of band 1 at map points (x, y); NaN where any of the four
    surrounding cell centres is no-data or outside. Reads only the window the points span.
    When ``crs`` is given and differs from the raster's, the points are reprojected."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    with rasterio.open(path) as src:
        if crs is not None and rasterio.crs.CRS.from_user_input(crs) != src.crs:
            x, y = Transformer.from_crs(crs, src.crs, always_xy=True).transform(x, y)
            x, y = np.asarray(x), np.asarray(y)
        col, row = ~src.transform @ (x, y)
        col, row = np.asarray(col) - 0.5, np.asarray(row) - 0.5  # centre-based indices
        out = np.full(x.shape, np.nan)
        inside = (col >= 0) & (row >= 0) & (col <= src.width - 1) & (row <= src.height - 1)
        if not inside.any():
            return out
        c0 = int(np.floor(col[inside].min()))
        r0 = int(np.floor(row[inside].min()))
        c1 = min(int(np.floor(col[inside].max())) + 2, src.width)
        r1 = min(int(np.floor(row[inside].max())) + 2, src.height)
        data = src.read(1, window=Window(c0, r0, c1 - c0, r1 - r0), masked=True)
    values = data.astype(np.float64).filled(np.nan)
    values[~np.isfinite(values)] = np.nan
    out[inside] = bilinear(values, col[inside] - c0, row[inside] - r0)
    return out


def bilinear(values: np.ndarray, col: np.ndarray, row: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of a 2-D array at fractional (col, row) indices of cell
    centres, which must lie within [0, cols - 1] x [0, rows - 1]; NaN propagates."""
    rows, cols = values.shape
    c0 = np.clip(np.floor(col).astype(np.int64), 0, max(cols - 2, 0))
    r0 = np.clip(np.floor(row).astype(np.int64), 0, max(rows - 2, 0))
    c1 = np.minimum(c0 + 1, cols - 1)
    r1 = np.minimum(r0 + 1, rows - 1)
    fc = col - c0
    fr = row - r0
    top = values[r0, c0] * (1 - fc) + values[r0, c1] * fc
    bottom = values[r1, c0] * (1 - fc) + values[r1, c1] * fc
    return top * (1 - fr) + bottom * fr


@dataclass(frozen=True)
class Profile:
    """A DEM and a reference compared along one polyline (metres; NaN = gap)."""

    samples: Samples
    dem_m: np.ndarray
    reference_m: np.ndarray

    @property
    def difference_m(self) -> np.ndarray:
        """DEM minus reference at each sample."""
        return self.dem_m - self.reference_m

    def figures(self) -> dict[str, float]:
        """RMSE, bias, NMAD... of the difference (pipeline.stats), and the length (m)."""
        stats = difference_stats(self.difference_m)
        return {"length_m": float(self.samples.distance_m[-1]), **stats}

    def rows(self) -> list[dict[str, float | None]]:
        """One record per sample (distance, x, y, dem, reference, difference), None = gap."""
        def value(v: float) -> float | None:
            return float(v) if np.isfinite(v) else None
        return [{"distance_m": float(d), "x": float(x), "y": float(y), "dem_m": value(a),
                 "reference_m": value(b), "difference_m": value(a - b)}
                for d, x, y, a, b in zip(self.samples.distance_m, self.samples.x,
                                         self.samples.y, self.dem_m, self.reference_m)]


def compare_along(dem: Path | str, reference: Path | str, vertices: np.ndarray,
                  spacing_m: float, crs: str) -> Profile:
    """Sample a DEM and a reference raster (any CRS) along a polyline given in ``crs``
    map metres, every ``spacing_m`` metres. Raises ProfileError when the line misses the
    DEM entirely."""
    samples = sample_polyline(vertices, spacing_m)
    dem_values = sample_raster(dem, samples.x, samples.y, crs)
    if not np.isfinite(dem_values).any():
        raise ProfileError("the profile line does not cross the DEM's valid cells")
    reference_values = sample_raster(reference, samples.x, samples.y, crs)
    return Profile(samples, dem_values, reference_values)
