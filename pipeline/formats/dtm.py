"""Reference DTMs (LRO NAC GeoTIFFs): what the catalog records about one, read by windows.

A reference DTM must be a GeoTIFF in a metric lunar map projection (equirectangular or
stereographic on the 1737.4 km sphere, IAU_2015:301xx and the like). Longitudes are 0..360 east.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rasterio
from pyproj import CRS, Transformer
from pyproj.exceptions import CRSError
from rasterio.errors import RasterioError
from rasterio.transform import xy as pixel_xy
from rasterio.windows import Window

from pipeline.constants import MOON_RADIUS_M
from pipeline.errors import DtmError
from pipeline.geometry.geodesy import LonLatBox, lonlat_bbox

WINDOW_PIXELS = 4_000_000
"""Target number of pixels per window when scanning a raster (about 16 MB of float32)."""

EDGE_SAMPLES = 32
"""Points per raster edge when mapping a DTM's boundary to longitude and latitude."""

LUNAR_RADIUS_TOLERANCE_M = 10_000.0
"""How far a CRS's semi-major axis may be from the lunar radius and still count as lunar."""

ASSIGN_CRS_HINT = 'gdal_edit.py -a_srs "+proj=eqc +R=1737400 +units=m +no_defs" FILE'


@dataclass(frozen=True)
class DtmInfo:
    """What the catalog records about one reference DTM.

    ``bounds`` is (left, bottom, right, top) in CRS units (metres); ``resolution`` is the pixel
    size (x, y) in metres; ``nodata_fraction`` is the share of pixels without a height (0..1).
    """

    path: Path
    crs_wkt: str
    bounds: tuple[float, float, float, float]
    resolution: tuple[float, float]
    width: int
    height: int
    nodata_fraction: float
    lonlat: LonLatBox


def read_dtm_info(path: Path | str) -> DtmInfo:
    """Read the georeferencing and the no-data share of a DTM GeoTIFF, window by window.

    Raises DtmError when the file is unreadable, has no CRS or geotransform, or its CRS is
    not a metric lunar one.
    """
    path = Path(path)
    try:
        with rasterio.open(path) as ds:
            crs = _lunar_crs(ds, path)
            return DtmInfo(
                path=path,
                crs_wkt=crs.to_wkt(),
                bounds=tuple(ds.bounds),
                resolution=tuple(ds.res),
                width=ds.width,
                height=ds.height,
                nodata_fraction=nodata_fraction(ds),
                lonlat=_dataset_lonlat_bbox(ds, crs),
            )
    except (RasterioError, CRSError) as exc:
        raise DtmError(f"{path} is not a readable GeoTIFF DTM: {exc}") from exc


def _lunar_crs(ds: rasterio.DatasetReader, path: Path) -> CRS:
    """The dataset's CRS as pyproj, checked to be georeferenced, lunar and in metres."""
    if ds.crs is None:
        raise DtmError(f"{path} has no CRS: assign one with {ASSIGN_CRS_HINT}")
    if ds.transform.is_identity:
        raise DtmError(f"{path} has no geotransform: georeference it (gdal_translate -a_ullr)")
    crs = CRS.from_wkt(ds.crs.to_wkt())
    radius = crs.ellipsoid.semi_major_metre if crs.ellipsoid else float("nan")
    if not abs(radius - MOON_RADIUS_M) <= LUNAR_RADIUS_TOLERANCE_M:
        raise DtmError(
            f"{path} has a CRS of another body (semi-major axis {radius:.0f} m, the Moon's is "
            f"{MOON_RADIUS_M:.0f} m): assign the lunar CRS with {ASSIGN_CRS_HINT}"
        )
    unit = crs.axis_info[0].unit_name if crs.axis_info else "unknown"
    if not crs.is_projected or unit not in ("metre", "meter"):
        raise DtmError(
            f"{path} is in {unit} coordinates, not a metric map projection: reproject it with "
            'gdalwarp -t_srs "+proj=eqc +R=1737400 +units=m +no_defs"'
        )
    return crs


def row_windows(ds: rasterio.DatasetReader) -> Iterator[Window]:
    """Full-width windows of whole blocks, about WINDOW_PIXELS pixels each, top to bottom."""
    block_rows = ds.block_shapes[0][0]
    blocks = max(1, WINDOW_PIXELS // (ds.width * block_rows))
    step = blocks * block_rows
    for row in range(0, ds.height, step):
        yield Window(0, row, ds.width, min(step, ds.height - row))


def nodata_fraction(ds: rasterio.DatasetReader, band: int = 1) -> float:
    """Share of pixels of a band that hold no value (no-data, masked, or NaN), 0..1."""
    invalid = 0
    for window in row_windows(ds):
        data = ds.read(band, window=window, masked=True)
        bad = np.ma.getmaskarray(data)
        if np.issubdtype(data.dtype, np.floating):
            bad |= np.isnan(data.data)
        invalid += int(bad.sum())
    return invalid / (ds.width * ds.height)


def _dataset_lonlat_bbox(ds: rasterio.DatasetReader, crs: CRS) -> LonLatBox:
    """Longitude/latitude box of the raster's outline, densified along each edge."""
    t = np.linspace(0.0, 1.0, EDGE_SAMPLES, endpoint=False)
    w, h = ds.width, ds.height
    cols = np.concatenate([t * w, np.full_like(t, w), (1 - t) * w, np.zeros_like(t)])
    rows = np.concatenate([np.zeros_like(t), t * h, np.full_like(t, h), (1 - t) * h])
    xs, ys = pixel_xy(ds.transform, rows, cols, offset="ul")
    to_lonlat = Transformer.from_crs(crs, crs.geodetic_crs, always_xy=True)
    lons, lats = to_lonlat.transform(xs, ys)
    return lonlat_bbox(lons, lats)
