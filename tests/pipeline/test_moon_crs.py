"""Every GeoTIFF the pipeline writes names the Moon: the IAU 2015 lunar sphere of PROJ's
IAU_2015 authority (radius 1737400 m), read back with rasterio (GDAL) and pyproj, and
gdalsrsinfo when the machine has it; the named CRS projects exactly as the unnamed sphere
did, so nothing moves."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import rasterio
from affine import Affine
from pyproj import CRS, Transformer

from pipeline.formats.raster import Grid, write_dem
from pipeline.geometry.geodesy import (
    MOON_GEOGRAPHIC,
    local_crs,
    lonlat_to_xyz,
    moon_crs,
)
from pipeline.stage import StageContext
from pipeline.stages.mosaic import mosaic
from pipeline.stages.tiled_grid import grid_tiles
from pipeline.stages.tiles import Tile, map_tiles

UNNAMED_STERE = "+proj=stere +lat_0=-13 +lon_0=25 +k=1 +x_0=0 +y_0=0 +R=1737400 +units=m +no_defs"
UNNAMED_EQC = "+proj=eqc +lat_ts=-13 +lon_0=25 +R=1737400 +units=m +no_defs"
UNNAMED_LONLAT = "+proj=longlat +R=1737400 +no_defs"
EARTH = "+proj=stere +lat_0=-13 +lon_0=25 +k=1 +x_0=0 +y_0=0 +R=6371000 +units=m +no_defs"


def assert_names_the_moon(path: Path) -> None:
    """The GeoTIFF's CRS, as GDAL reads it, is on the IAU 2015 Moon sphere."""
    with rasterio.open(path) as src:
        wkt = src.crs.to_wkt()
    crs = CRS.from_wkt(wkt)
    assert "Moon" in crs.datum.name and "Moon" in crs.ellipsoid.name, crs.datum.name
    assert crs.ellipsoid.semi_major_metre == 1737400.0
    assert crs.ellipsoid.semi_minor_metre == 1737400.0
    moon = CRS.from_user_input(MOON_GEOGRAPHIC)
    assert crs.geodetic_crs.equals(moon, ignore_axis_order=True)  # GeoTIFF keeps no IAU code
    if shutil.which("gdalsrsinfo"):
        text = subprocess.run(
            ["gdalsrsinfo", "-o", "wkt2", str(path)], capture_output=True, text=True, check=True
        ).stdout
        assert "Moon (2015)" in text and "1737400" in text


def test_local_crs_is_on_the_iau_2015_moon_and_projects_as_the_unnamed_sphere():
    crs = CRS.from_user_input(local_crs(25.0, -13.0))
    assert crs.datum.name == "Moon (2015) - Sphere"
    assert crs.ellipsoid.semi_major_metre == 1737400.0
    lon, lat = np.array([25.0, 25.3, 24.8]), np.array([-13.0, -12.7, -13.4])
    named = Transformer.from_crs(MOON_GEOGRAPHIC, crs, always_xy=True).transform(lon, lat)
    unnamed = Transformer.from_crs(
        "+proj=longlat +R=1737400", UNNAMED_STERE, always_xy=True
    ).transform(lon, lat)
    np.testing.assert_allclose(named, unnamed, atol=1e-6)
    assert np.allclose(named[0][0], 0.0) and np.allclose(named[1][0], 0.0)


def test_moon_crs_names_unnamed_lunar_spheres_and_leaves_other_bodies_alone():
    for text in (UNNAMED_STERE, UNNAMED_EQC, UNNAMED_LONLAT):
        named = CRS.from_user_input(moon_crs(text))
        assert named.datum.name == "Moon (2015) - Sphere"
        lon, lat = np.array([25.0, 25.4]), np.array([-13.0, -12.6])
        np.testing.assert_allclose(
            Transformer.from_crs(MOON_GEOGRAPHIC, named, always_xy=True).transform(lon, lat),
            Transformer.from_crs("+proj=longlat +R=1737400", text, always_xy=True).transform(
                lon, lat
            ),
            atol=1e-6,
        )
    assert moon_crs(EARTH) == EARTH
    already = local_crs(10.0, 5.0)
    assert moon_crs(already) == already


def test_write_dem_names_the_moon_whatever_the_lunar_crs_given(tmp_path):
    for name, crs in (
        ("stere", UNNAMED_STERE),
        ("eqc", UNNAMED_EQC),
        ("local", local_crs(25, -13)),
    ):
        grid = Grid(Affine(1.0, 0.0, -8.0, 0.0, -1.0, 8.0), (16, 16), crs)
        path = tmp_path / f"{name}.tif"
        write_dem(np.zeros(grid.shape), grid, path)
        assert_names_the_moon(path)


def test_the_grid_stage_rasters_name_the_moon(tmp_path):
    rng = np.random.default_rng(0)
    lon = 25.0 + rng.uniform(-1e-3, 1e-3, 4000)
    lat = -13.0 + rng.uniform(-1e-3, 1e-3, 4000)
    xyz = lonlat_to_xyz(lon, lat, rng.normal(0, 1, lon.size))

    def cloud(tile: Tile, folder: Path) -> dict:  # one tile holding the points
        np.savez(
            folder / "points.npz",
            xyz=xyz,
            error=np.ones(lon.size),
            intensity=np.full(lon.size, 0.5),
        )
        return {"points": lon.size}

    points, out = tmp_path / "points", tmp_path / "grid"
    points.mkdir(), out.mkdir()
    tiles = [Tile("r0c0", 0, 0, 1, 1)]
    map_tiles(StageContext({}, tmp_path, points, {}), tiles, cloud)
    grid_tiles(StageContext({}, tmp_path, out, {}), points, tiles, 2.0, 2.0)
    for name in ("dem.tif", "error.tif", "count.tif", "ortho.tif"):
        assert_names_the_moon(out / name)


@pytest.mark.parametrize("crs", [UNNAMED_STERE, local_crs(25.0, -13.0)])
def test_the_mosaic_rasters_name_the_moon(tmp_path, crs):
    grid = Grid(Affine(1.0, 0.0, -20.0, 0.0, -1.0, 20.0), (40, 40), crs)
    first, second = tmp_path / "a.tif", tmp_path / "b.tif"
    write_dem(np.zeros(grid.shape), grid, first)
    shifted = Grid(Affine(1.0, 0.0, -10.0, 0.0, -1.0, 10.0), (40, 40), crs)
    write_dem(np.ones(shifted.shape), shifted, second)
    mosaic([(first, 2), (second, 1)], tmp_path / "m.tif")
    for path in tmp_path.glob("m*.tif"):
        assert_names_the_moon(path)
