"""DEM map tiles in the DEM's own map CRS: the tile matrix and the heights of one tile.

Zoom z of Z = ``max_zoom`` (zoom Z shows DEM cells one to one, zoom 0 fits the DEM in one
tile, as ``server.catalog.tiling`` does for images) has r = 2**(Z - z) DEM cells per tile pixel, a
resolution of posting * r metres per pixel. The matrix's origin is the DEM's top-left
corner (left, top); tile (x, y) of zoom z covers map x in [left + 256 x r p, left + 256
(x + 1) r p) and map y in (top - 256 (y + 1) r p, top - 256 y r p], p the posting, y counted
down from the top. Tile pixel (i, j) (column, row) is the average of the DEM cells
[i r, (i + 1) r) x [j r, (j + 1) r) of the tile, its value sits at the pixel centre.

A tile pixel that would reach past the DEM's right or bottom edge (only where the DEM's
size is not a multiple of r) is left empty, as are pixels beyond the DEM.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from affine import Affine
from rasterio.enums import Resampling
from rasterio.windows import Window

from pipeline.formats.raster import Grid
from server.catalog.browse import TILE_SIZE, max_zoom
from server.catalog.tiling import TileRangeError, resolutions
from server.review.rasters import open_raster, with_nan


@dataclass(frozen=True)
class TileMatrix:
    """The tile matrix of one DEM grid."""

    grid: Grid

    @property
    def max_zoom(self) -> int:
        return max_zoom(self.grid.shape[1], self.grid.shape[0])

    @property
    def origin(self) -> tuple[float, float]:
        """Map (x, y) of the DEM's top-left corner, metres."""
        return float(self.grid.transform.c), float(self.grid.transform.f)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(min x, min y, max x, max y) of the DEM, metres."""
        rows, cols = self.grid.shape
        left, top = self.origin
        return left, top - rows * self.grid.posting_m, left + cols * self.grid.posting_m, top

    def resolutions(self) -> list[float]:
        """Metres per tile pixel at zoom 0 .. max_zoom: posting * 2**(Z - z)."""
        return [self.grid.posting_m * r for r in resolutions(self.max_zoom)]

    def factor(self, z: int) -> int:
        """DEM cells per tile pixel at zoom z."""
        return 2 ** (self.max_zoom - z)

    def check(self, z: int, x: int, y: int) -> None:
        """TileRangeError naming the valid range unless tile (x, y) of zoom z exists."""
        if not 0 <= z <= self.max_zoom:
            raise TileRangeError(f"zoom {z} is outside 0..{self.max_zoom}")
        span = TILE_SIZE * self.factor(z)
        across, down = -(-self.grid.shape[1] // span), -(-self.grid.shape[0] // span)
        if not (0 <= x < across and 0 <= y < down):
            raise TileRangeError(
                f"tile ({x}, {y}) is outside zoom {z}, which has tiles x 0.."
                f"{across - 1} and y 0..{down - 1}"
            )

    def tile_grid(self, z: int, x: int, y: int, margin: int = 0) -> Grid:
        """The grid of tile pixels of (z, x, y), widened by ``margin`` pixels each side."""
        r = self.factor(z)
        cell = self.grid.posting_m * r
        left, top = self.origin
        transform = Affine(
            cell,
            0.0,
            left + (x * TILE_SIZE - margin) * cell,
            0.0,
            -cell,
            top - (y * TILE_SIZE - margin) * cell,
        )
        size = TILE_SIZE + 2 * margin
        return Grid(transform, (size, size), self.grid.crs)


def read_tile_heights(
    path: str, matrix: TileMatrix, z: int, x: int, y: int, margin: int = 0
) -> np.ndarray:
    """Heights (m, NaN = empty) of tile (z, x, y) and ``margin`` pixels around it, shape
    (256 + 2 margin) squared, read from the DEM window at the tile's resolution."""
    r = matrix.factor(z)
    size = TILE_SIZE + 2 * margin
    out = np.full((size, size), np.nan)
    rows, cols = matrix.grid.shape
    first_col, first_row = x * TILE_SIZE - margin, y * TILE_SIZE - margin  # tile pixels
    c0, r0 = max(first_col, 0), max(first_row, 0)
    c1, r1 = min(first_col + size, cols // r), min(first_row + size, rows // r)
    if c1 <= c0 or r1 <= r0:
        return out
    window = Window(c0 * r, r0 * r, (c1 - c0) * r, (r1 - r0) * r)
    src = open_raster(path)
    data = src.read(1, window=window, out_shape=(r1 - r0, c1 - c0), resampling=Resampling.average)
    out[r0 - first_row : r1 - first_row, c0 - first_col : c1 - first_col] = with_nan(
        data, src.nodata
    )
    return out
