"""Terrain surfaces that camera rays are intersected with: a gridded DEM in any lunar CRS.

Heights are metres above the 1737.4 km sphere. Raster pixel-centre convention is GDAL's:
the affine transform maps the corner of pixel (0, 0); its centre is at (0.5, 0.5).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rasterio
from affine import Affine
from pyproj import CRS, Transformer
from rasterio.windows import Window

from pipeline.constants import MOON_RADIUS_M
from pipeline.errors import DtmError
from pipeline.geometry.geodesy import ray_sphere, xyz_to_lonlat

MOON_LONLAT = CRS.from_proj4(f"+proj=longlat +R={MOON_RADIUS_M:.0f} +no_defs +type=crs")


class DemSurface:
    """Bilinear heights from a DEM array with its affine transform and CRS."""

    def __init__(
        self, heights: np.ndarray, transform: Affine, crs: CRS | str, nodata: float | None = None
    ) -> None:
        self.heights = np.asarray(heights, dtype=float)
        if nodata is not None:
            self.heights = np.where(self.heights == nodata, np.nan, self.heights)
        self.transform = transform
        self.crs = CRS.from_user_input(crs)
        self._inverse = ~transform
        self._to_map = Transformer.from_crs(MOON_LONLAT, self.crs, always_xy=True)

    @classmethod
    def from_raster(cls, path: str | Path, window: Window | None = None) -> DemSurface:
        """Read band 1 of a DEM file (optionally a window of it)."""
        try:
            with rasterio.open(path) as src:
                if src.crs is None:
                    raise DtmError(f"{path}: DEM has no CRS")
                heights = src.read(1, window=window, masked=True).filled(np.nan)
                transform = src.window_transform(window) if window else src.transform
                return cls(heights, transform, src.crs)
        except rasterio.RasterioIOError as exc:
            raise DtmError(f"{path}: cannot read DEM ({exc})") from None

    @property
    def posting_m(self) -> float:
        """The coarser of the two pixel sizes, in CRS units (metres for lunar projections)."""
        return float(max(abs(self.transform.a), abs(self.transform.e)))

    @property
    def height_range(self) -> tuple[float, float]:
        """Lowest and highest valid heights (m)."""
        return float(np.nanmin(self.heights)), float(np.nanmax(self.heights))

    def height_at_xyz(self, xyz: np.ndarray) -> np.ndarray:
        """Bilinear DEM height (m) under body-fixed points (N, 3); NaN outside or on no-data."""
        lon, lat, _ = xyz_to_lonlat(xyz)
        x, y = self._to_map.transform(lon, lat)
        col, row = self._inverse @ (np.asarray(x), np.asarray(y))
        return bilinear(self.heights, np.asarray(row) - 0.5, np.asarray(col) - 0.5)

    def intersect(self, origin: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """First intersection (N, 3) body-fixed m of rays with the terrain; NaN where a ray
        meets no valid DEM cell.

        The ray is followed downwards from the highest to the lowest DEM height in steps
        that move it at most half a DEM post sideways; the first step that goes below the
        terrain brackets the surface, which bisection then locates to 1 mm in height.
        """
        low, high = self.height_range
        low, high = low - 1.0, high + 1.0
        up = origin / np.linalg.norm(origin, axis=-1, keepdims=True)
        cos_incidence = np.clip(-np.einsum("ij,ij->i", direction, up), 1e-3, 1.0)
        tan_incidence = np.sqrt(1.0 - cos_incidence**2) / cos_incidence
        step = 0.5 * self.posting_m / max(float(tan_incidence.max()), 1e-3)
        levels = np.arange(high, low - step, -step)
        above = np.full(len(origin), high)
        below = np.full(len(origin), np.nan)
        for h in levels[1:]:
            todo = np.isnan(below)
            if not todo.any():
                break
            gap = h - self._terrain(origin[todo], direction[todo], h)
            hit = gap <= 0
            idx = np.flatnonzero(todo)
            below[idx[hit]] = h
            above[idx[~hit]] = h
        found = ~np.isnan(below)
        result = np.full(origin.shape, np.nan)
        if found.any():
            h = self._bisect(origin[found], direction[found], above[found], below[found])
            result[found] = ray_sphere(origin[found], direction[found], MOON_RADIUS_M + h)
        return result

    def _terrain(
        self, origin: np.ndarray, direction: np.ndarray, h: np.ndarray | float
    ) -> np.ndarray:
        """DEM height under the point where rays cross the sphere of radius R + h."""
        return self.height_at_xyz(ray_sphere(origin, direction, MOON_RADIUS_M + h))

    def _bisect(self, origin, direction, above, below, tolerance_m: float = 1e-3) -> np.ndarray:
        while np.max(above - below) > tolerance_m:
            mid = 0.5 * (above + below)
            gap = mid - self._terrain(origin, direction, mid)
            under = ~(gap > 0)  # a no-data cell counts as terrain: stay bracketed
            below = np.where(under, mid, below)
            above = np.where(under, above, mid)
        return 0.5 * (above + below)


def bilinear(grid: np.ndarray, row: np.ndarray, col: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of ``grid`` at fractional (row, col) of cell centres; NaN
    outside the grid or where a neighbour is NaN."""
    rows, cols = grid.shape
    inside = (row >= 0) & (col >= 0) & (row < rows - 1) & (col < cols - 1)
    row, col = np.where(inside, row, 0.0), np.where(inside, col, 0.0)
    r0, c0 = np.floor(row).astype(int), np.floor(col).astype(int)
    fr, fc = row - r0, col - c0
    value = (
        grid[r0, c0] * (1 - fr) * (1 - fc)
        + grid[r0, c0 + 1] * (1 - fr) * fc
        + grid[r0 + 1, c0] * fr * (1 - fc)
        + grid[r0 + 1, c0 + 1] * fr * fc
    )
    return np.where(inside, value, np.nan)
