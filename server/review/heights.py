"""Heights under a point, for the maps' cursor readout: a DEM's own raster, the catalogued
reference DTMs covering a point, and an image pixel taken to the ground through its camera;
and a lattice of an image's positions on the ground, to drape the image on a map.

Points are longitude (east, degrees, any wrap; answered 0..360) and planetocentric
latitude (degrees) on the IAU 2015 lunar sphere of 1737.4 km. Heights are metres above
that sphere, as the DEMs and NAC DTMs hold them: bilinear between the raster's cell
centres in its own map CRS (``server.review.warp.sample_points``), None where any of the
four surrounding centres is no-data or the point lies off the raster. Rasters are opened
through ``server.core.datasets.open_raster`` with the allowed folders, so that the real
path of every file read is checked (``server.core.file_access``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rasterio.errors import RasterioError
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from pipeline.formats.product import Product as ImageProduct
from pipeline.geometry.geodesy import LonLatBox, lonlat_to_xyz, xyz_to_lonlat
from server.core.file_access import FileRefused
from server.core.models import ReferenceDtm, bbox_overlaps
from server.review.profiles import LUNAR_LONLAT
from server.review.rasters import ReviewError, open_raster
from server.review.warp import sample_points, transformer

MAX_COVERING_DTMS = 8
"""Reference DTMs tried at most for one point (finest first)."""
PIXEL_ITERATIONS = 5
PIXEL_TOLERANCE_M = 0.01
"""A pixel's ray is met with the sphere at the height found under its last ground point,
at most PIXEL_ITERATIONS times, until that height changes by less than this (m)."""


@dataclass(frozen=True)
class PointHeight:
    """A ground point (lon 0..360 east, lat, degrees), its height (m above the 1737.4 km
    sphere; None without a covering raster), and the raster's name and DEM id."""

    lon: float
    lat: float
    height_m: float | None = None
    source: str | None = None
    source_id: str | None = None


HeightAt = Callable[[float, float], PointHeight]
"""The height at (lon, lat) degrees from some rasters."""


def raster_height(
    path: Path | str, lon: float, lat: float, roots: Sequence[Path], kind: str = "DEM"
) -> float | None:
    """The raster's height (m) at (lon, lat) degrees, bilinear in its own CRS; None where
    it has none there. FileRefused when its real path lies outside ``roots``."""
    src = open_raster(path, roots, kind)
    x, y = transformer(LUNAR_LONLAT, src.crs.to_wkt()).transform((lon + 180.0) % 360.0 - 180.0, lat)
    value = sample_points(src, np.array([x]), np.array([y]))[0]
    return float(value) if np.isfinite(value) else None


def dem_height(
    path: Path, lon: float, lat: float, roots: Sequence[Path], name: str, dem_id: str
) -> PointHeight:
    """The DEM's height at (lon, lat) degrees, named ``name`` and ``dem_id``."""
    height = raster_height(path, lon, lat, roots)
    return PointHeight(
        lon % 360.0,
        lat,
        height,
        name if height is not None else None,
        dem_id if height is not None else None,
    )


def covering_dtms(session: Session, lon: float, lat: float) -> list[ReferenceDtm]:
    """The catalogued reference DTMs whose lon/lat box holds the point, finest first (at
    most MAX_COVERING_DTMS)."""
    east = lon % 360.0
    query = (
        select(ReferenceDtm)
        .where(bbox_overlaps(ReferenceDtm, LonLatBox(east, east, lat, lat)))
        .order_by(func.abs(ReferenceDtm.resolution_x), ReferenceDtm.path)
        .limit(MAX_COVERING_DTMS)
    )
    return list(session.scalars(query))


def reference_height(
    session: Session, lon: float, lat: float, roots: Sequence[Path]
) -> PointHeight:
    """The height at (lon, lat) degrees of the finest catalogued reference DTM holding a
    value there (files now missing, unreadable or leading outside ``roots`` skipped)."""
    for row in covering_dtms(session, lon, lat):
        try:
            height = raster_height(row.path, lon, lat, roots, "reference DTM")
        except (FileRefused, RasterioError, OSError):
            continue
        if height is not None:
            return PointHeight(lon % 360.0, lat, height, Path(row.path).name, f"dtm:{row.id}")
    return PointHeight(lon % 360.0, lat)


def pixel_ground(product: ImageProduct, x: float, y: float, height_at: HeightAt) -> PointHeight:
    """Where the ray of image position (x, y) (sample, line; CSM: pixel edges at whole
    numbers) meets the terrain ``height_at`` gives: on the sphere first, then at the height
    found under the last ground point (PIXEL_ITERATIONS, PIXEL_TOLERANCE_M). Without a
    height there, the point on the sphere. ReviewError when the ray misses the Moon."""
    height = 0.0
    found = height_at(*_ray_lonlat(product, x, y, height))
    for _ in range(PIXEL_ITERATIONS):
        if found.height_m is None or abs(found.height_m - height) < PIXEL_TOLERANCE_M:
            break
        height = found.height_m
        found = height_at(*_ray_lonlat(product, x, y, height))
    return found


def _ray_lonlat(product: ImageProduct, x: float, y: float, height_m: float) -> tuple[float, float]:
    """(lon, lat) degrees where the ray of image position (x, y) meets the sphere of
    1737.4 km + ``height_m``."""
    ground = product.camera.image_to_ground([y], [x], height_m)
    lon, lat, _ = xyz_to_lonlat(ground)
    if not (np.isfinite(lon).all() and np.isfinite(lat).all()):
        raise ReviewError(f"the ray of image pixel ({x:g}, {y:g}) misses the Moon")
    return float(lon[0]), float(lat[0])


@dataclass(frozen=True)
class GroundGrid:
    """Where a lattice of image positions lies on the ground: ``lonlat[row][column]`` =
    [lon, lat] degrees (longitudes continuous from the first point, so they may pass 360
    or fall below 0 across the seam) of the image fraction (column / (size - 1) of the
    samples, row / (size - 1) of the lines), pixel edges (CSM: the first row and column
    are the image's outer edges); all on the sphere of 1737.4 km + ``height_m``, the height
    of ``source`` under the image centre (0 without a covering raster).
    ``footprint_offset_m``: the mean distance (m) from the lattice's corners to the
    catalogued footprint's corners (the label's), None without a footprint."""

    size: int
    height_m: float
    source: str | None
    lonlat: list[list[list[float]]]
    footprint_offset_m: float | None


def ground_grid(
    product: ImageProduct,
    size: int,
    height_at: HeightAt,
    footprint: Sequence[Sequence[float]] | None = None,
) -> GroundGrid:
    """The product's image on the ground through its camera, on a ``size`` x ``size``
    lattice (see ``GroundGrid``), for draping the image on a map: unlike the bilinear map
    of the footprint's four corners, it follows the camera's attitude and rate along the
    strip. ``footprint``: the label's corners (lon, lat degrees; upper-left, upper-right,
    lower-right, lower-left in image order). ReviewError when a ray misses the Moon."""
    lines, samples = product.camera.lines, product.camera.samples
    centre = pixel_ground(product, samples / 2, lines / 2, height_at)
    height = centre.height_m if centre.height_m is not None else 0.0
    fraction = np.linspace(0.0, 1.0, size)
    row, column = np.meshgrid(fraction * lines, fraction * samples, indexing="ij")
    xyz = product.camera.image_to_ground(row.ravel(), column.ravel(), height)
    lon, lat, _ = xyz_to_lonlat(xyz)
    if not (np.isfinite(lon).all() and np.isfinite(lat).all()):
        raise ReviewError("a ray of the image misses the Moon: its camera does not see it")
    lon = lon[0] + (lon - lon[0] + 180.0) % 360.0 - 180.0
    offset = None
    if footprint is not None:
        corners = xyz.reshape(size, size, 3)[[0, 0, -1, -1], [0, -1, -1, 0]]
        ring = np.asarray(footprint, dtype=float)[:4]
        label = lonlat_to_xyz(ring[:, 0], ring[:, 1], height)
        offset = float(np.linalg.norm(corners - label, axis=-1).mean())
    points = np.stack([lon, lat], axis=-1).reshape(size, size, 2)
    source = centre.source if centre.height_m is not None else None
    return GroundGrid(size, height, source, points.round(9).tolist(), offset)
