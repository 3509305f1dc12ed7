"""Rasters of a synthetic site: the NAC-like reference DTM, the truth DEM and ortho image."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rasterio
from affine import Affine
from rasterio.warp import Resampling, calculate_default_transform, reproject
from scipy.ndimage import gaussian_filter

from pipeline.constants import MOON_RADIUS_M
from pipeline.fileio import atomic_path
from pipeline.synthetic.scenario import NacSpec
from pipeline.synthetic.terrain import Terrain

NAC_NODATA = -3.4028226550889045e38
"""The no-data value of LRO NAC DTM products."""


def nac_crs(lat_deg: float) -> str:
    """The projection a NAC DTM of this latitude comes in: polar stereographic poleward
    of 60 deg, equirectangular with its true-scale latitude at the site otherwise."""
    if abs(lat_deg) >= 60:
        pole = -90 if lat_deg < 0 else 90
        return (
            f"+proj=stere +lat_0={pole} +lon_0=0 +k=1 +x_0=0 +y_0=0 "
            f"+R={MOON_RADIUS_M:.0f} +units=m +no_defs"
        )
    return (
        f"+proj=eqc +lat_ts={lat_deg:.6f} +lat_0=0 +lon_0=0 +x_0=0 +y_0=0 "
        f"+R={MOON_RADIUS_M:.0f} +units=m +no_defs"
    )


def write_nac_dtm(
    terrain: Terrain, spec: NacSpec, lat_deg: float, path: Path, rng: np.random.Generator
) -> None:
    """Average the truth to the NAC posting, add correlated noise and voids, reproject to
    the NAC projection (bilinear) and write a GeoTIFF with NAC's no-data value."""
    factor = max(1, int(round(spec.posting_m / terrain.posting_m)))
    rows, cols = (s // factor * factor for s in terrain.heights.shape)
    coarse = (
        terrain.heights[:rows, :cols]
        .reshape(rows // factor, factor, cols // factor, factor)
        .mean(axis=(1, 3))
    )
    noise = gaussian_filter(rng.standard_normal(coarse.shape), 1.5)
    coarse = coarse + noise * (spec.noise_m / max(noise.std(), 1e-12))
    field = gaussian_filter(rng.standard_normal(coarse.shape), 6.0)
    coarse[field > np.quantile(field, 1.0 - spec.void_fraction)] = np.nan
    src_transform = terrain.transform @ Affine.scale(factor)
    dst_crs = nac_crs(lat_deg)
    transform, width, height = calculate_default_transform(
        terrain.crs,
        dst_crs,
        coarse.shape[1],
        coarse.shape[0],
        *rasterio.transform.array_bounds(coarse.shape[0], coarse.shape[1], src_transform),
        resolution=spec.posting_m,
    )
    out = np.full((height, width), np.nan, dtype=np.float32)
    reproject(
        coarse.astype(np.float32),
        out,
        src_transform=src_transform,
        src_crs=terrain.crs,
        dst_transform=transform,
        dst_crs=dst_crs,
        resampling=Resampling.bilinear,
        src_nodata=np.nan,
        dst_nodata=np.nan,
    )
    write_geotiff(
        np.where(np.isnan(out), NAC_NODATA, out).astype(np.float32),
        transform,
        dst_crs,
        path,
        nodata=NAC_NODATA,
    )


def write_geotiff(
    array: np.ndarray, transform: Affine, crs: str, path: Path, nodata: float | None = None
) -> None:
    """One-band tiled, ZSTD-compressed GeoTIFF, written atomically."""
    profile = dict(
        driver="GTiff",
        width=array.shape[1],
        height=array.shape[0],
        count=1,
        dtype=array.dtype.name,
        crs=crs,
        transform=transform,
        nodata=nodata,
        tiled=True,
        blockxsize=256,
        blockysize=256,
        compress="zstd",
        zstd_level=1,
    )
    with atomic_path(path) as temporary:
        with rasterio.open(temporary, "w", **profile) as dst:
            dst.write(array, 1)
