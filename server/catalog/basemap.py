"""The user's basemap (``OHRC_BASEMAP``): a local GeoTIFF (for example a downloaded LROC WAC
mosaic, in any lunar CRS GDAL reads) rendered as PNG map tiles, or a tile URL the browser
fetches itself: an XYZ template (``{z}``, ``{x}``, ``{y}``) in the grid below, or a WMTS one,
REST or KVP (``{TileMatrix}``, ``{TileRow}``, ``{TileCol}``, as a WMTS ``ResourceURL`` or a
GetTile query names them) of a geographic tile matrix set laid out as OGC's
InspireCRS84Quad: TileMatrix z has 2**(z + 1) x 2**z tiles from 180 W, 90 N, so that it is
the grid below with its columns started half a turn west (``WMTS_LON_ORIGIN``).

Tile grid (both kinds): geographic, longitudes 0..360 east from the left edge, latitudes
90 N at the top; zoom z has 2**(z + 1) x 2**z tiles of TILE_SIZE pixels, each
180 / 2**z degrees square, so zoom 0 is the Moon in two tiles. In the catalog map's
equirectangular projection (centred on 180 E) this grid is the map's own, tile for tile;
the polar maps reproject it. A GeoTIFF tile is warped with GDAL (bilinear) from the source
overview nearest the tile's resolution, stretched from the source's 2nd to 98th percentile
(per band; three bands and more are shown as RGB) to 8 bits, transparent where the source
has no data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Literal

import numpy as np
import rasterio
from rasterio.crs import CRS
from rasterio.enums import Resampling
from rasterio.transform import from_bounds
from rasterio.warp import reproject

from pipeline.constants import MOON_RADIUS_M
from pipeline.errors import OhrcError
from server.catalog.tiling import encode_png

TILE_SIZE = 256
MAX_ZOOM = 20
STRETCH_PERCENTILES = (2.0, 98.0)
STRETCH_SAMPLE_PX = 1024
"""Largest side of the decimated read the stretch percentiles come from."""
GEOGRAPHIC = CRS.from_proj4(f"+proj=longlat +R={MOON_RADIUS_M:.0f} +lon_wrap=180 +no_defs")
"""Planetocentric longitude (0..360 east) and latitude on the lunar sphere, degrees."""


XYZ_KEYS = ("{z}", "{x}", "{y}")
WMTS_KEYS = ("{TileMatrix}", "{TileRow}", "{TileCol}")
BasemapKind = Literal["geotiff", "xyz", "wmts"]
WMTS_LON_ORIGIN = -180.0
"""Longitude (degrees east) of the left edge of a WMTS basemap's tile columns."""


class BasemapError(OhrcError):
    """A basemap setting or tile that cannot be served (the message says what to fix)."""


@dataclass(frozen=True)
class Basemap:
    """The configured basemap: a GeoTIFF ``path``, or a ``url`` template of ``kind`` xyz or
    wmts."""

    name: str
    path: Path | None = None
    url: str | None = None
    kind: BasemapKind = "geotiff"

    @property
    def lon_origin(self) -> float:
        """Longitude (degrees east) of the left edge of the tile columns."""
        return WMTS_LON_ORIGIN if self.kind == "wmts" else 0.0


def parse_basemap(text: str) -> Basemap:
    """The basemap of an ``OHRC_BASEMAP`` value: an http(s) URL holding {z}, {x} and {y}
    (XYZ) or {TileMatrix}, {TileRow} and {TileCol} (WMTS, REST or KVP), or the path of a
    GeoTIFF file; BasemapError otherwise."""
    if text.startswith(("http://", "https://")):
        kinds: tuple[tuple[BasemapKind, tuple[str, ...]], ...] = (
            ("wmts", WMTS_KEYS),
            ("xyz", XYZ_KEYS),
        )
        for kind, keys in kinds:
            if all(key in text for key in keys):
                return Basemap(name=text.split("/")[2], url=text, kind=kind)
        raise BasemapError(
            f"OHRC_BASEMAP {text!r} is a URL without {{z}}, {{x}} and {{y}} (XYZ: 0..360 E, "
            "2 x 1 tiles at zoom 0) nor {TileMatrix}, {TileRow} and {TileCol} (WMTS: "
            "InspireCRS84Quad, from 180 W): give a tile URL template or a GeoTIFF path"
        )
    path = Path(text).expanduser().resolve()
    if not path.is_file():
        raise BasemapError(
            f"OHRC_BASEMAP {text!r} is neither an XYZ URL nor a file: give a GeoTIFF path"
        )
    return Basemap(name=path.name, path=path)


def tile_bounds(z: int, x: int, y: int) -> tuple[float, float, float, float]:
    """(west, south, east, north) degrees of tile (z, x, y); BasemapError naming the valid
    range for a tile outside the grid."""
    if not 0 <= z <= MAX_ZOOM:
        raise BasemapError(f"zoom {z} is outside 0..{MAX_ZOOM}")
    if not (0 <= x < 2 ** (z + 1) and 0 <= y < 2**z):
        raise BasemapError(
            f"tile ({x}, {y}) is outside zoom {z}, which has x 0..{2 ** (z + 1) - 1}, "
            f"y 0..{2**z - 1}"
        )
    span = 180.0 / 2**z
    return x * span, 90.0 - (y + 1) * span, (x + 1) * span, 90.0 - y * span


def _metres_per_unit(crs: CRS) -> float:
    """Metres per CRS unit at the equator: a degree of the sphere for a geographic CRS."""
    return math.radians(1.0) * MOON_RADIUS_M if crs.is_geographic else crs.linear_units_factor[1]


def _overview_level(path: Path, metres_per_px: float) -> int | None:
    """The coarsest overview level of the GeoTIFF still finer than ``metres_per_px``
    (None: the full resolution)."""
    with rasterio.open(path) as src:
        native = min(src.res) * _metres_per_unit(src.crs)
        level = None
        for index, factor in enumerate(src.overviews(1)):
            if native * factor <= metres_per_px:
                level = index
        return level


@lru_cache(maxsize=8)
def _stretch(path: Path, modified: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-band (low, high) of the stretch (the source's values at STRETCH_PERCENTILES,
    from a decimated read); ``modified`` keys the cache to the file's version."""
    with rasterio.open(path) as src:
        scale = max(1.0, max(src.width, src.height) / STRETCH_SAMPLE_PX)
        shape = (max(1, int(src.height / scale)), max(1, int(src.width / scale)))
        bands = _bands(src.count)
        data = src.read(bands, out_shape=(len(bands), *shape), masked=True).astype(float)
    values = data.filled(np.nan).reshape(len(bands), -1)
    low, high = np.nanpercentile(values, STRETCH_PERCENTILES, axis=1)
    return low, np.where(high > low, high, low + 1.0)


def _bands(count: int) -> list[int]:
    """The bands shown: red, green and blue for three and more, else the first."""
    return [1, 2, 3] if count >= 3 else [1]


def render_tile(path: Path, z: int, x: int, y: int) -> bytes:
    """The PNG of tile (z, x, y) of the GeoTIFF ``path`` (module docstring): RGBA, 8 bits,
    alpha 0 outside the source's data; BasemapError for a tile outside the grid or a file
    GDAL cannot read or reproject."""
    west, south, east, north = tile_bounds(z, x, y)
    metres_per_px = math.radians(east - west) * MOON_RADIUS_M / TILE_SIZE
    try:
        low, high = _stretch(path, path.stat().st_mtime)
        level = _overview_level(path, metres_per_px)
        options = {} if level is None else {"overview_level": level}
        with rasterio.open(path, **options) as src:
            bands = _bands(src.count)
            out = np.full((len(bands), TILE_SIZE, TILE_SIZE), np.nan, np.float32)
            reproject(
                source=rasterio.band(src, bands),
                destination=out,
                src_nodata=src.nodata,
                dst_transform=from_bounds(west, south, east, north, TILE_SIZE, TILE_SIZE),
                dst_crs=GEOGRAPHIC,
                dst_nodata=np.nan,
                resampling=Resampling.bilinear,
            )
    except (rasterio.errors.RasterioError, OSError) as exc:
        raise BasemapError(f"basemap {path.name}: {exc}") from exc
    scaled = (out - low[:, None, None]) * (255.0 / (high - low))[:, None, None]
    grey = np.clip(np.nan_to_num(scaled, nan=0.0) + 0.5, 0, 255).astype(np.uint8)
    colour = np.repeat(grey, 3, axis=0) if len(bands) == 1 else grey[::-1]  # BGR for OpenCV
    alpha = np.where(np.isnan(out).any(axis=0), 0, 255).astype(np.uint8)
    return encode_png(np.dstack([*colour, alpha]))
