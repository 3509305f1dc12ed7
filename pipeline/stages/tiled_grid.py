"""The tiles' point clouds gridded into one DEM without a global point array
(docs/architecture.md, Tiles): the grid stage's rasters, and align's regridding of the
moved clouds.

The map frame is the local stereographic frame of the median of a bounded sample of the
points (every k-th point of every tile). Each tile splats its own points
(``pipeline.geometry.gridding.splat``) onto its part of the grid: cells aligned to
multiples of the posting, covering its points grown by the search radius, holding the
weighted sums of height, error and intensity, the weight and the count (``part.npy``).
The parts are then added in tile order band by band into the DEM, error, count and ortho
COGs (``pipeline.formats.raster.CogWriter``), each COG a unit of work of its own. Since
every cell's sums come from all the points within reach of it whatever tile they belong
to, the DEM is the one gridding the whole cloud at once would give: no seam, and the same
bits whatever the number of workers and the order the tiles finished in.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from affine import Affine
from pyproj import Transformer

from pipeline.camera.surface import MOON_LONLAT
from pipeline.coreg.steps import transform_points
from pipeline.errors import OhrcError
from pipeline.fileio import mapped_array, save_arrays
from pipeline.formats.raster import NODATA, CogWriter
from pipeline.geometry.geodesy import LocalFrame, local_crs, lonlat_to_xyz, xyz_to_lonlat
from pipeline.geometry.gridding import splat
from pipeline.stage import StageContext
from pipeline.stages.tiles import Tile, map_ordered, map_tiles, read_tile_done, tile_folder

SAMPLE_POINTS = 200_000
"""Points of the whole cloud the map frame's centre is the median of."""
BAND_CELLS = 1_000_000
"""Grid cells assembled at a time (rows of the whole width)."""
PART = "part.npy"


@dataclass(frozen=True)
class MapMove:
    """A rigid move of body-fixed points given in a DEM's map frame: ``matrix`` (4 x 4, on
    column vectors (x, y, height, 1), map metres) in the frame of ``crs``."""

    matrix: np.ndarray
    crs: str

    def apply(self, xyz: np.ndarray) -> np.ndarray:
        """Body-fixed points (N, 3) m moved."""
        return from_map(transform_points(to_map(xyz, self.crs), self.matrix), self.crs)


def to_map(xyz: np.ndarray, crs: str) -> np.ndarray:
    """(N, 3) map points (x, y, height) of body-fixed points (m) in a DEM's CRS."""
    lon, lat, height = xyz_to_lonlat(xyz)
    x, y = Transformer.from_crs(MOON_LONLAT, crs, always_xy=True).transform(lon, lat)
    return np.column_stack([x, y, height])


def from_map(points: np.ndarray, crs: str) -> np.ndarray:
    """(N, 3) body-fixed points (m) of map points (x, y, height) in a DEM's CRS."""
    lon, lat = Transformer.from_crs(crs, MOON_LONLAT, always_xy=True).transform(
        points[:, 0], points[:, 1]
    )
    return lonlat_to_xyz(np.asarray(lon), np.asarray(lat), points[:, 2])


def tile_cloud(
    points_stage: Path, tile: Tile, move: MapMove | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One tile's triangulated points (xyz body-fixed m, error m, intensity), moved."""
    with np.load(tile_folder(points_stage, tile) / "points.npz") as cloud:
        xyz, error, intensity = cloud["xyz"], cloud["error"], cloud["intensity"]
    return (move.apply(xyz) if move is not None and len(xyz) else xyz), error, intensity


def sample_cloud(points_stage: Path, tiles: list[Tile], move: MapMove | None = None) -> np.ndarray:
    """Every k-th point of every tile (about ``SAMPLE_POINTS`` in all), moved; body-fixed m."""
    counts = [
        (read_tile_done(tile_folder(points_stage, t)) or {"points": 0})["points"] for t in tiles
    ]
    step = max(1, sum(counts) // SAMPLE_POINTS)
    parts = []
    for tile, count in zip(tiles, counts):
        if count:
            xyz = mapped_array(tile_folder(points_stage, tile) / "points.npz", "xyz")
            parts.append(np.array(xyz[::step]))  # the sampled rows' pages read, copied
    if not parts:
        raise OhrcError(
            "no points to grid: the stereo stage found no valid disparity "
            "(check its valid_fraction; try a larger ncc_radius or a lower min_ncc)"
        )
    sample = np.vstack(parts)
    return move.apply(sample) if move is not None else sample


def grid_tiles(
    context: StageContext,
    points_stage: Path,
    tiles: list[Tile],
    posting: float,
    radius: float,
    move: MapMove | None = None,
) -> dict[str, Any]:
    """Grid the tiles' clouds (of ``points_stage``, moved by ``move``) at ``posting`` m
    within ``radius`` m into ``context.out`` (dem.tif, error.tif, count.tif, ortho.tif);
    return the figures."""
    lon, lat, _ = xyz_to_lonlat(np.median(sample_cloud(points_stage, tiles, move), axis=0))
    centre = (float(lon), float(lat))
    parts = map_tiles(context, tiles, splat_tile, points_stage, centre, posting, radius, move)
    crs = local_crs(*centre)
    figures = assemble(context, tiles, parts, posting, crs)
    for tile in tiles:
        (tile_folder(context.out, tile) / PART).unlink(missing_ok=True)
    points = sum(p["points"] for p in parts.values())
    seconds = sum(p["splat_seconds"] for p in parts.values())
    return {
        "posting_m": posting,
        "search_radius_m": radius,
        "crs": crs,
        "points": points,
        "points_per_second": points / max(seconds, 1e-9),
        **figures,
    }


def splat_tile(
    tile: Tile,
    folder: Path,
    points_stage: Path,
    centre: tuple[float, float],
    posting: float,
    radius: float,
    move: MapMove | None,
) -> dict[str, Any]:
    """Splat one tile's points onto its part of the grid (``PART``: 5 x rows x cols
    float64: weighted sums of height, error, intensity; weight; count); returns the part's
    place: ``bounds`` (west, south, east, north) of its points' cells, ``origin`` (west,
    north) and ``shape`` of the part, grown by the reach of ``radius``."""
    import time

    xyz, error, intensity = tile_cloud(points_stage, tile, move)
    if len(xyz) == 0:
        return {"points": 0, "splat_seconds": 0.0}
    x, y, h = LocalFrame.at(*centre).to_local(xyz)
    reach = int(np.ceil(radius / posting))
    west, east = np.floor(x.min() / posting), np.ceil(x.max() / posting)
    south, north = np.floor(y.min() / posting), np.ceil(y.max() / posting)
    shape = (int(north - south) + 1 + 2 * reach, int(east - west) + 1 + 2 * reach)
    origin = ((west - reach) * posting, (north + reach) * posting)
    transform = Affine(posting, 0.0, origin[0], 0.0, -posting, origin[1])
    values = np.column_stack([h, error, intensity]).astype(np.float64)
    started = time.perf_counter()
    sums, weights, counts = splat(x, y, values, transform, shape, radius)
    seconds = time.perf_counter() - started
    part = np.stack([sums[..., 0], sums[..., 1], sums[..., 2], weights, counts])
    save_arrays(folder / PART, array=part)
    return {
        "points": int(len(xyz)),
        "splat_seconds": seconds,
        "bounds": [float(v * posting) for v in (west, south, east, north)],
        "origin": [float(v) for v in origin],
        "shape": list(shape),
    }


@dataclass(frozen=True)
class Assembly:
    """Where the tiles' parts go: the grid covering every tile's points (``shape`` rows x
    columns of ``posting`` m, its north-west corner at map (``west``, ``north``) m, cells
    aligned to multiples of the posting) in ``crs``, and the tiles with points and their
    parts' places (``splat_tile``'s figures), in tile order."""

    placed: list[tuple[Tile, dict[str, Any]]]
    west: float
    north: float
    posting: float
    shape: tuple[int, int]
    crs: str

    @property
    def transform(self) -> Affine:
        return Affine(self.posting, 0.0, self.west, 0.0, -self.posting, self.north)


def _mean(band: np.ndarray) -> np.ndarray:
    """The mean (sums over weights) of a band of (sums, weights, counts), NODATA where empty."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(band[2] == 0, NODATA, band[0] / band[1]).astype(np.float32)


def _ortho(band: np.ndarray) -> np.ndarray:
    """The mean intensity of a band of (sums, weights, counts) as 1..255, 0 where empty."""
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = band[0] / band[1]
    return np.where(band[2] == 0, 0, np.clip(mean * 254 + 1, 1, 255)).astype(np.uint8)


def _count(band: np.ndarray) -> np.ndarray:
    """The point counts of a band of (counts,)."""
    return band[0].astype(np.int32)


class Raster(NamedTuple):
    """One of the grid stage's rasters: its dtype and no-data value, the channels of the
    parts' sums it is made of (the count's last), the function making it of a band of
    them, and whether its filled cells' count and range are wanted (the DEM's)."""

    dtype: str
    nodata: float | None
    channels: tuple[int, ...]
    make: Callable[[np.ndarray], np.ndarray]
    summarised: bool = False


RASTERS = {
    "dem.tif": Raster("float32", NODATA, (0, 3, 4), _mean, summarised=True),
    "error.tif": Raster("float32", NODATA, (1, 3, 4), _mean),
    "count.tif": Raster("int32", None, (4,), _count),
    "ortho.tif": Raster("uint8", 0, (2, 3, 4), _ortho),
}
"""The grid stage's rasters, the largest to write first."""


def assemble(
    context: StageContext,
    tiles: list[Tile],
    parts: dict[str, dict[str, Any]],
    posting: float,
    crs: str,
) -> dict[str, Any]:
    """Add the tiles' parts, in tile order, band by band into the grid covering every
    tile's points; write the four COGs, each a unit of work of its own (over Dask when the
    job has a client: their compression is most of the assembly's time)."""
    placed = [(tile, parts[tile.id]) for tile in tiles if parts[tile.id]["points"]]
    bounds = np.array([p["bounds"] for _, p in placed])
    west, south = bounds[:, 0].min(), bounds[:, 1].min()
    east, north = bounds[:, 2].max(), bounds[:, 3].max()
    shape = (int(round((north - south) / posting)) + 1, int(round((east - west) / posting)) + 1)
    assembly = Assembly(placed, float(west), float(north), posting, shape, crs)
    written = map_ordered(context, write_raster, list(RASTERS), context.out, assembly)
    dem = written[0]
    return {
        "size": [shape[1], shape[0]],
        "valid_fraction": dem["filled"] / (shape[0] * shape[1]),
        "height_min_m": dem["min"],
        "height_max_m": dem["max"],
    }


def write_raster(name: str, out: Path, assembly: Assembly) -> dict[str, Any]:
    """Write one of ``RASTERS`` into ``out`` by bands of rows; return, for a summarised one,
    its filled cells' count and the least and greatest of their values (None when none is
    filled)."""
    raster = RASTERS[name]
    rows_per_band = max(1, BAND_CELLS // assembly.shape[1])
    filled, low, high = 0, np.inf, -np.inf
    with CogWriter(
        out / name, assembly.shape, raster.dtype, assembly.transform, assembly.crs, raster.nodata
    ) as writer:
        for row in range(0, assembly.shape[0], rows_per_band):
            rows = min(rows_per_band, assembly.shape[0] - row)
            band = _band_sums(out, assembly, row, rows, raster.channels)
            values = raster.make(band)
            writer.write(row, values)
            if raster.summarised:
                values = values[band[-1] > 0]
                filled += values.size
                if values.size:
                    low, high = min(low, float(values.min())), max(high, float(values.max()))
    if not raster.summarised:
        return {}
    return {"filled": filled, "min": low if filled else None, "max": high if filled else None}


def _band_sums(
    out: Path, assembly: Assembly, row: int, rows: int, channels: tuple[int, ...]
) -> np.ndarray:
    """Rows ``row`` .. ``row + rows`` of the parts' sums ``channels`` added in tile order
    (channels x rows x columns)."""
    cols = assembly.shape[1]
    band = np.zeros((len(channels), rows, cols))
    for tile, part in assembly.placed:
        top = int(round((assembly.north - part["origin"][1]) / assembly.posting))
        left = int(round((part["origin"][0] - assembly.west) / assembly.posting))
        height, width = part["shape"]
        r0, r1 = max(row, top), min(row + rows, top + height)
        c0, c1 = max(0, left), min(cols, left + width)
        if r0 >= r1 or c0 >= c1:
            continue
        sums = np.load(tile_folder(out, tile) / PART, mmap_mode="r")
        for index, channel in enumerate(channels):
            band[index, r0 - row : r1 - row, c0:c1] += sums[
                channel, r0 - top : r1 - top, c0 - left : c1 - left
            ]
    return band
