"""Elevation profiles along polylines: sample points at a spacing, bilinear heights read by
windows, and the comparison of two rasters (OHRC DEM and NAC DTM) along the line.

Frames: polylines are given in the map coordinates (metres) of a CRS, or as lon/lat degrees
(0..360 east) and projected with pyproj. Raster values sit at cell centres: the centre of
cell (row, col) is ``transform @ (col + 0.5, row + 0.5)``. A sample whose four surrounding
centres are not all valid is a gap (NaN), never an extrapolation.

Reads are bounded: the points are grouped by the square of ``WINDOW_CELLS`` cells their
cell lies in, and each group is read as the window it spans (at most WINDOW_CELLS + 1 cells
a side), so a profile across a huge DEM reads the windows along its line, never the whole
raster nor the bounding box of a long diagonal.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rasterio
from pyproj import Transformer
from rasterio.io import DatasetReader
from rasterio.windows import Window

from pipeline.errors import OhrcError
from pipeline.geometry.stats import difference_stats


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


WINDOW_CELLS = 512
"""Side (cells) of the squares that group the points of one read (1 MB of float32)."""


def sample_raster(
    raster: Path | str | DatasetReader,
    x: np.ndarray,
    y: np.ndarray,
    crs: str | None = None,
    window_cells: int = WINDOW_CELLS,
) -> np.ndarray:
    """Bilinear values of band 1 at map points (x, y); NaN where any of the four
    surrounding cell centres is no-data or outside. ``raster`` is a path or a dataset the
    caller keeps open. Reads only the windows of ``sample_windows``. When ``crs`` is given
    and differs from the raster's, the points are reprojected."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    opened = nullcontext(raster) if isinstance(raster, DatasetReader) else rasterio.open(raster)
    with opened as src:
        if crs is not None and rasterio.crs.CRS.from_user_input(crs) != src.crs:
            x, y = Transformer.from_crs(crs, src.crs, always_xy=True).transform(x, y)
            x, y = np.asarray(x), np.asarray(y)
        col, row = ~src.transform @ (x, y)
        col, row = np.asarray(col) - 0.5, np.asarray(row) - 0.5  # centre-based indices
        out = np.full(x.shape, np.nan)
        inside = np.flatnonzero(
            (col >= 0) & (row >= 0) & (col <= src.width - 1) & (row <= src.height - 1)
        )
        for group, window in sample_windows(
            col[inside], row[inside], src.width, src.height, window_cells
        ):
            points = inside[group]
            data = src.read(1, window=window, masked=True)
            values = data.astype(np.float64).filled(np.nan)
            values[~np.isfinite(values)] = np.nan
            out[points] = bilinear(
                values, col[points] - window.col_off, row[points] - window.row_off
            )
    return out


def sample_windows(
    col: np.ndarray, row: np.ndarray, width: int, height: int, window_cells: int = WINDOW_CELLS
) -> Iterator[tuple[np.ndarray, Window]]:
    """Groups of points, as indices into ``col`` and ``row`` (centre-based fractional cell
    indices inside a raster of width x height cells), with the window holding the four cell
    centres around each of them: one group per square of ``window_cells`` cells that holds
    a point's upper-left neighbour, its window at most window_cells + 1 cells a side."""
    if window_cells < 1:
        raise ValueError(f"window_cells must be at least 1, got {window_cells}")
    left = np.floor(col).astype(np.int64)
    top = np.floor(row).astype(np.int64)
    squares_across = -(-width // window_cells)
    square = (top // window_cells) * squares_across + left // window_cells
    order = np.argsort(square, kind="stable")
    for group in np.split(order, np.flatnonzero(np.diff(square[order])) + 1):
        if group.size == 0:
            continue
        c0, r0 = int(left[group].min()), int(top[group].min())
        c1 = min(int(left[group].max()) + 2, width)
        r1 = min(int(top[group].max()) + 2, height)
        yield group, Window(c0, r0, c1 - c0, r1 - r0)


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
        """RMSE, bias, NMAD... of the difference (pipeline.geometry.stats), and the length (m)."""
        stats = difference_stats(self.difference_m)
        return {"length_m": float(self.samples.distance_m[-1]), **stats}

    def rows(self) -> list[dict[str, float | None]]:
        """One record per sample (distance, x, y, dem, reference, difference), None = gap."""

        def value(v: float) -> float | None:
            return float(v) if np.isfinite(v) else None

        return [
            {
                "distance_m": float(d),
                "x": float(x),
                "y": float(y),
                "dem_m": value(a),
                "reference_m": value(b),
                "difference_m": value(a - b),
            }
            for d, x, y, a, b in zip(
                self.samples.distance_m,
                self.samples.x,
                self.samples.y,
                self.dem_m,
                self.reference_m,
            )
        ]


def compare_along(
    dem: Path | str, reference: Path | str, vertices: np.ndarray, spacing_m: float, crs: str
) -> Profile:
    """Sample a DEM and a reference raster (any CRS) along a polyline given in ``crs``
    map metres, every ``spacing_m`` metres. Raises ProfileError when the line misses the
    DEM entirely."""
    samples = sample_polyline(vertices, spacing_m)
    dem_values = sample_raster(dem, samples.x, samples.y, crs)
    if not np.isfinite(dem_values).any():
        raise ProfileError("the profile line does not cross the DEM's valid cells")
    reference_values = sample_raster(reference, samples.x, samples.y, crs)
    return Profile(samples, dem_values, reference_values)


def transect_vertices(transects: object, crs: str) -> list[tuple[str, np.ndarray]]:
    """(name, vertices N x 2 map metres of ``crs``) of GeoJSON lines in lon/lat degrees
    (0..360 east): a LineString, a Feature, a FeatureCollection, or a list of these. A
    feature's ``properties.name`` names its line; others are numbered ``transect<k>``."""
    items = transects if isinstance(transects, list) else [transects]
    lines: list[tuple[str | None, object]] = []
    for item in items:
        if not isinstance(item, dict):
            raise ProfileError(f"a transect must be a GeoJSON object, got {item!r}")
        if item.get("type") == "FeatureCollection":
            lines.extend(_feature_line(feature) for feature in item.get("features") or [])
        elif item.get("type") == "Feature":
            lines.append(_feature_line(item))
        else:
            lines.append((None, item))
    out = []
    for index, (name, geometry) in enumerate(lines, start=1):
        if not isinstance(geometry, dict) or geometry.get("type") != "LineString":
            raise ProfileError(f"transect {index} is not a GeoJSON LineString: {geometry!r}")
        try:
            lonlat = np.asarray(geometry["coordinates"], dtype=np.float64)
        except (KeyError, TypeError, ValueError) as exc:
            raise ProfileError(
                f"transect {index}: coordinates must be [[lon, lat], ...] degrees ({exc})"
            ) from exc
        if lonlat.ndim != 2 or lonlat.shape[0] < 2 or lonlat.shape[1] < 2:
            raise ProfileError(f"transect {index}: a line needs at least two [lon, lat] points")
        if np.abs(lonlat[:, 1]).max() > 90:
            raise ProfileError(f"transect {index}: latitude outside -90..90 (give [lon, lat])")
        out.append((name or f"transect{index}", lonlat_to_map(lonlat[:, 0], lonlat[:, 1], crs)))
    return out


def _feature_line(feature: object) -> tuple[str | None, object]:
    if not isinstance(feature, dict):
        raise ProfileError(f"a transect feature must be a GeoJSON Feature, got {feature!r}")
    name = (feature.get("properties") or {}).get("name")
    return (str(name) if name is not None else None), feature.get("geometry")


RELIEF_ANGLES_DEG = np.arange(0.0, 180.0, 15.0)
"""Directions (deg anticlockwise from east) tried by ``relief_transects``."""


def relief_transects(
    heights: np.ndarray, transform, count: int = 2, min_separation_deg: float = 45.0
) -> list[np.ndarray]:
    """Straight lines (2 x 2 map metres: start, end) through the centroid of the valid
    cells of a north-up DEM along the directions whose sampled heights vary most, each
    trimmed to the first and last valid sample; directions are at least
    ``min_separation_deg`` apart. ``transform`` is the grid's affine (cell corners)."""
    valid = np.isfinite(heights)
    if valid.sum() < 4:
        raise ProfileError("the DEM has too few valid cells to choose transects across it")
    rows, cols = np.nonzero(valid)
    row0, col0 = rows.mean(), cols.mean()  # centre-based indices of the centroid
    reach = float(np.hypot(*heights.shape))
    t = np.arange(-reach, reach + 0.5, 1.0)
    candidates = []
    for angle in RELIEF_ANGLES_DEG:
        a = np.radians(angle)
        col, row = col0 + t * np.cos(a), row0 - t * np.sin(a)
        inside = (
            (col >= 0) & (row >= 0) & (col <= heights.shape[1] - 1) & (row <= heights.shape[0] - 1)
        )
        values = np.full(t.shape, np.nan)
        values[inside] = bilinear(heights, col[inside], row[inside])
        finite = np.flatnonzero(np.isfinite(values))
        if finite.size < 8:
            continue
        ends = finite[[0, -1]]
        corners = np.column_stack(transform @ (col[ends] + 0.5, row[ends] + 0.5))
        candidates.append((float(np.var(values[finite])), float(angle), corners))
    chosen: list[tuple[float, float, np.ndarray]] = []
    for candidate in sorted(candidates, key=lambda c: -c[0]):
        if all(_angle_apart(candidate[1], c[1]) >= min_separation_deg for c in chosen):
            chosen.append(candidate)
        if len(chosen) == count:
            break
    if not chosen:
        raise ProfileError(
            "no straight line through the DEM's centre crosses enough valid cells for a profile"
        )
    return [c[2] for c in chosen]


def _angle_apart(a: float, b: float) -> float:
    """Angle (deg, 0..90) between two undirected line directions."""
    d = abs(a - b) % 180.0
    return min(d, 180.0 - d)
