"""Profiles and difference statistics against closed forms: a bilinear surface is sampled
exactly, gaps stay gaps, reads stay within bounded windows along the line, reprojection of
the line is honoured, the statistics match their textbook definitions."""

from __future__ import annotations

import numpy as np
import pytest
import rasterio
from affine import Affine
from pyproj import Transformer

from pipeline.formats.raster import Grid, hillshade, write_dem
from pipeline.geometry.profile import (
    WINDOW_CELLS,
    ProfileError,
    compare_along,
    lonlat_to_map,
    sample_polyline,
    sample_raster,
    sample_windows,
)
from pipeline.geometry.stats import difference_stats, nmad

CRS = "+proj=stere +lat_0=-13 +lon_0=25 +k=1 +x_0=0 +y_0=0 +R=1737400 +units=m +no_defs"


def surface(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A bilinear surface (bilinear interpolation reproduces it exactly)."""
    return 100.0 + 0.3 * x - 0.2 * y + 0.01 * x * y


@pytest.fixture
def dem(tmp_path):
    grid = Grid(Affine(0.5, 0, -32.0, 0, -0.5, 32.0), (128, 128), CRS)
    x, y = grid.centres()
    heights = surface(x, y)
    heights[60:70, 60:70] = np.nan
    path = tmp_path / "dem.tif"
    write_dem(heights, grid, path)
    return path


def test_polyline_samples_are_evenly_spaced_and_end_on_the_last_vertex():
    samples = sample_polyline(np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 10.0]]), 1.0)
    assert samples.distance_m[-1] == pytest.approx(11.0)
    assert np.allclose(np.diff(samples.distance_m), 1.0)
    assert (samples.x[-1], samples.y[-1]) == (3.0, 10.0)
    assert (samples.x[5], samples.y[5]) == pytest.approx((3.0, 4.0))


def test_bilinear_samples_equal_the_analytic_surface_and_gaps_stay_gaps(dem):
    rng = np.random.default_rng(1)
    x, y = rng.uniform(-31.7, 31.7, (2, 500))  # within the outermost cell centres
    values = sample_raster(dem, x, y)
    near_hole = (np.abs(x - (-32 + 65 * 0.5)) < 3.5) & (np.abs(y - (32 - 65 * 0.5)) < 3.5)
    good = ~near_hole
    assert np.allclose(values[good], surface(x[good], y[good]), atol=1e-3)  # float32 file
    hole_x, hole_y = -32 + 65 * 0.5, 32 - 65 * 0.5
    assert np.isnan(sample_raster(dem, np.array([hole_x]), np.array([hole_y])))[0]
    assert np.isnan(sample_raster(dem, np.array([500.0]), np.array([0.0])))[0]


def test_small_windows_give_the_same_values_from_a_path_or_an_open_raster(dem):
    """Windows of 8 cells split the 128 x 128 DEM into 256 squares: the values are those of
    the default reads (bit for bit), and gaps stay gaps."""
    samples = sample_polyline(np.array([[-31.7, 31.7], [31.7, -31.7], [-31.7, -20.0]]), 0.3)
    whole = sample_raster(dem, samples.x, samples.y)
    with rasterio.open(dem) as src:
        windowed = sample_raster(src, samples.x, samples.y, window_cells=8)
        assert not src.closed  # the caller's dataset stays open
    assert np.array_equal(whole, windowed, equal_nan=True)
    valid = np.isfinite(whole)
    assert 0 < (~valid).sum() < 0.1 * valid.sum()  # the line crosses the hole
    assert np.allclose(whole[valid], surface(samples.x, samples.y)[valid], atol=1e-3)


def test_windows_along_a_diagonal_of_a_huge_raster_stay_small():
    """A line across 200 000 x 200 000 cells, a sample every 0.7 cells: every window is at
    most WINDOW_CELLS + 1 cells a side and holds its points' four neighbours; together they
    cover every point once and 0.2 % of the raster (the line's bounding box is half of it)."""
    side = 200_000
    t = np.arange(0.0, side - 1.0, 0.7)
    col, row = t, (side - 1.0) - 0.5 * t
    covered = np.zeros(t.size, int)
    area = 0
    for group, window in sample_windows(col, row, side, side):
        assert window.width <= WINDOW_CELLS + 1 and window.height <= WINDOW_CELLS + 1
        assert (np.floor(col[group]) >= window.col_off).all()
        assert (
            np.minimum(np.floor(col[group]) + 1, side - 1) < window.col_off + window.width
        ).all()
        assert (np.floor(row[group]) >= window.row_off).all()
        assert (
            np.minimum(np.floor(row[group]) + 1, side - 1) < window.row_off + window.height
        ).all()
        covered[group] += 1
        area += window.width * window.height
    assert (covered == 1).all()
    assert area < 2e-3 * side * side


def test_a_line_given_in_lonlat_samples_the_same_places(dem):
    vertices = np.array([[-20.0, -20.0], [20.0, 25.0]])
    lon, lat = Transformer.from_crs(
        CRS, "+proj=longlat +R=1737400 +no_defs", always_xy=True
    ).transform(vertices[:, 0], vertices[:, 1])
    assert np.allclose(lonlat_to_map(np.asarray(lon) % 360, lat, CRS), vertices, atol=1e-6)


def test_comparison_along_a_line_reports_the_offset(dem, tmp_path):
    grid = Grid.of(dem)
    x, y = grid.centres()
    write_dem(surface(x, y) - 0.25, grid, tmp_path / "reference.tif")
    profile = compare_along(
        dem, tmp_path / "reference.tif", np.array([[-30.0, 0.0], [30.0, 0.0]]), 0.5, CRS
    )
    figures = profile.figures()
    assert figures["bias"] == pytest.approx(0.25, abs=1e-4)
    assert figures["rmse"] == pytest.approx(0.25, abs=1e-4)
    assert figures["length_m"] == pytest.approx(60.0)
    assert len(profile.rows()) == len(profile.samples.distance_m)
    with pytest.raises(ProfileError, match="does not cross"):
        compare_along(dem, tmp_path / "reference.tif", np.array([[900.0, 0], [950.0, 0]]), 0.5, CRS)
    with pytest.raises(ProfileError, match="two vertices"):
        compare_along(dem, tmp_path / "reference.tif", np.array([[0.0, 0.0]]), 0.5, CRS)


def test_statistics_match_their_definitions():
    d = np.array([1.0, -1.0, 2.0, 4.0, np.nan])
    stats = difference_stats(d)
    assert stats["count"] == 4 and stats["bias"] == pytest.approx(1.5)
    assert stats["rmse"] == pytest.approx(np.sqrt(22 / 4))
    assert stats["std"] == pytest.approx(np.sqrt(np.mean((d[:4] - 1.5) ** 2)))
    assert stats["median"] == pytest.approx(1.5)
    assert nmad(d) == pytest.approx(1.4826 * 1.5)
    assert np.isnan(difference_stats(np.array([np.nan]))["rmse"])
    normal = np.random.default_rng(0).normal(0, 2.0, 200_000)
    assert nmad(normal) == pytest.approx(2.0, rel=0.01)


def test_hillshade_of_a_plane_is_the_cosine_of_the_sun_to_normal_angle():
    y, x = np.mgrid[0:16, 0:16] * 1.0
    heights = 0.5 * x  # rises to the east (columns), slope 0.5 per metre
    shade = hillshade(heights, 1.0, azimuth_deg=90.0, altitude_deg=30.0)
    normal = np.array([-0.5, 0.0, 1.0]) / np.sqrt(1.25)
    sun = np.array([np.cos(np.radians(30)), 0.0, np.sin(np.radians(30))])
    assert np.allclose(shade, normal @ sun)
    north_rising = -0.5 * y  # row index grows southward, so heights rise to the north
    shade = hillshade(north_rising, 1.0, azimuth_deg=0.0, altitude_deg=30.0)
    sun = np.array([0.0, np.cos(np.radians(30)), np.sin(np.radians(30))])
    assert np.allclose(shade, np.array([0.0, -0.5, 1.0]) / np.sqrt(1.25) @ sun)
