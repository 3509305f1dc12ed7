"""Fill and mosaic against closed forms: the source raster of a filled DEM, edge weights
of a straight valid edge (distance / blend length), priority order, seam steps within twice
the NMAD on DEMs with independent noise (and a hard seam failing it), inputs in another
CRS reprojected, another body's CRS refused; the NAC-like DTM of the tiny preset fills."""

from __future__ import annotations

import json

import numpy as np
import pytest
import rasterio
from affine import Affine
from pyproj import Transformer

from pipeline.formats.dtm import DtmError
from pipeline.formats.raster import Grid, read_dem, resample_onto, write_dem
from pipeline.stages.fill import SOURCE_EMPTY, SOURCE_NAC, SOURCE_OHRC, fill
from pipeline.stages.mosaic import Layer, MosaicError, blend, edge_weights, mosaic
from pipeline.synthetic.archive import build_archive
from pipeline.synthetic.presets import tiny
from server.cli import main

LOCAL = "+proj=stere +lat_0=-13 +lon_0=25 +k=1 +x_0=0 +y_0=0 +R=1737400 +units=m +no_defs"
EQC = "+proj=eqc +lat_ts=-13 +lat_0=0 +lon_0=0 +x_0=0 +y_0=0 +R=1737400 +units=m +no_defs"
EARTH = "+proj=stere +lat_0=-13 +lon_0=25 +k=1 +x_0=0 +y_0=0 +R=6371000 +units=m +no_defs"
GRID = Grid(Affine(0.5, 0, -40.0, 0, -0.5, 40.0), (160, 160), LOCAL)


def terrain(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Smooth relief (m) in local map metres."""
    return 5.0 * np.sin(x / 9.0) * np.cos(y / 13.0) + 0.05 * x - 1500.0


def noisy_dem(path, grid=GRID, sigma=0.1, bias=0.0, seed=0, void=None):
    x, y = grid.centres()
    heights = terrain(x, y) + bias + np.random.default_rng(seed).normal(0, sigma, grid.shape)
    if void is not None:
        heights[void(x, y)] = np.nan
    write_dem(heights, grid, path)
    return path


def test_a_straight_valid_edge_weighs_distance_over_blend_length():
    valid = np.ones((50, 60), bool)
    valid[:, :20] = False
    weights = edge_weights(valid, 14)
    distance = np.arange(1, 41)  # first valid column is one cell from the last void one
    assert np.allclose(weights[:, 20:], np.minimum(distance / 14, 1.0)[None, :])
    assert (weights[:, :20] == 0).all()
    assert (edge_weights(np.ones((5, 5), bool), 14) == 1).all()  # no edge inside the grid


def test_priority_blending_composites_the_higher_dem_over_the_lower(tmp_path):
    high = noisy_dem(tmp_path / "high.tif", bias=0.3, seed=1, void=lambda x, y: x < -10)
    low = noisy_dem(tmp_path / "low.tif", seed=2)
    figures = mosaic([(low, 1), (high, 2)], tmp_path / "m.tif", blend_px=14)
    heights, grid = read_dem(tmp_path / "m.tif")
    h, _ = read_dem(high)
    lo, _ = read_dem(low)
    w = edge_weights(np.isfinite(h), 14)
    assert grid.transform == GRID.transform and grid.shape == GRID.shape
    assert grid.same_crs(GRID) and figures["inputs"][0]["path"] == str(high)
    assert np.allclose(heights[w == 1], h[w == 1], atol=1e-3)
    assert np.allclose(heights[w == 0], lo[w == 0], atol=1e-3)
    ramp = (w > 0) & (w < 1)
    assert np.allclose(heights[ramp], (w * h + (1 - w) * lo)[ramp], atol=1e-3)
    weight, _ = read_dem(tmp_path / "m_weight.tif")
    source, _ = read_dem(tmp_path / "m_source.tif")
    assert np.allclose(weight, w, atol=1e-6)
    assert set(np.unique(source[w == 1])) == {1} and set(np.unique(source[w == 0])) == {2}
    swapped = mosaic([(low, 2), (high, 1)], tmp_path / "s.tif")
    assert np.allclose(read_dem(tmp_path / "s.tif")[0], lo, atol=1e-3)  # low has no edge
    assert swapped["seams"][0]["input"] == str(low)  # over high, with no edge: no zone
    assert swapped["seams"][0]["zone_pairs"] == 0 and "ok" not in swapped["seams"][0]


def test_seam_steps_stay_within_twice_the_nmad_and_a_hard_seam_does_not(tmp_path):
    high = noisy_dem(tmp_path / "high.tif", bias=0.5, seed=3, void=lambda x, y: np.hypot(x, y) > 30)
    low = noisy_dem(tmp_path / "low.tif", seed=4)
    seam = mosaic([(high, 2), (low, 1)], tmp_path / "m.tif")["seams"][0]
    sigma = np.sqrt(2) * 0.1  # the difference of two independent noises
    assert seam["nmad_m"] == pytest.approx(sigma, rel=0.05)
    assert seam["bias_m"] == pytest.approx(0.5, abs=0.01)
    assert seam["ok"] and seam["mean_step_m"] <= 2 * seam["nmad_m"]
    # closed form of the blended step: noise term E|dn| ~ 1.128 sigma times the mean weight
    # in the zone, plus the bias spread over the blending length
    assert seam["mean_step_m"] < 0.7 * sigma + 0.5 / 14 + 0.02
    hard = mosaic([(high, 2), (low, 1)], tmp_path / "hard.tif", blend_px=1)["seams"][0]
    assert not hard["ok"] and hard["mean_step_m"] == pytest.approx(0.5, abs=0.05)


def test_inputs_in_other_projections_are_reprojected_onto_the_first(tmp_path):
    high = noisy_dem(tmp_path / "high.tif", sigma=0.0, void=lambda x, y: x > 0)
    transform = Affine(
        0.7,
        0,
        25.0 * np.pi / 180 * 1737400 * np.cos(np.radians(13)) - 45.0,
        0,
        -0.7,
        -13.0 * np.pi / 180 * 1737400 + 45.0,
    )
    eqc_grid = Grid(transform, (130, 130), EQC)
    x, y = eqc_grid.centres()
    lx, ly = Transformer.from_crs(EQC, LOCAL, always_xy=True).transform(x, y)
    write_dem(terrain(lx, ly), eqc_grid, tmp_path / "eqc.tif")
    figures = mosaic([(high, 2), (tmp_path / "eqc.tif", 1)], tmp_path / "m.tif", grid=GRID)
    heights, grid = read_dem(tmp_path / "m.tif")
    assert grid.same_crs(GRID) and figures["crs"] == GRID.crs
    gx, gy = GRID.centres()
    east = (gx > 5) & np.isfinite(heights)
    assert east.sum() > 5000
    # bilinear interpolation of the smooth relief at 0.7 m: errors of millimetres
    assert np.abs(heights[east] - terrain(gx, gy)[east]).max() < 0.02
    union = mosaic([(high, 2), (tmp_path / "eqc.tif", 1)], tmp_path / "u.tif")
    assert union["posting_m"] == 0.5 and union["size"][0] >= 160


def test_another_bodys_crs_and_missing_files_are_refused(tmp_path):
    good = noisy_dem(tmp_path / "good.tif")
    noisy_dem(tmp_path / "earth.tif", grid=Grid(GRID.transform, GRID.shape, EARTH))
    with pytest.raises(DtmError, match="another body"):
        mosaic([(good, 1), (tmp_path / "earth.tif", 2)], tmp_path / "m.tif")
    with pytest.raises(DtmError, match="another body"):
        mosaic([(good, 1)], tmp_path / "m.tif", nac=tmp_path / "earth.tif")
    with pytest.raises(MosaicError, match="no such DEM"):
        mosaic([(tmp_path / "absent.tif", 1)], tmp_path / "m.tif")
    with pytest.raises(MosaicError, match="at least one"):
        blend([])
    assert not (tmp_path / "m.tif").exists()


def test_blend_of_one_layer_is_that_layer():
    heights = np.arange(12.0).reshape(3, 4)
    heights[0, 0] = np.nan
    result = blend([Layer("only", 1.0, heights)])
    assert np.array_equal(result.heights, heights, equal_nan=True) and result.seams == []


@pytest.fixture(scope="module")
def tiny_nac(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny-archive")
    manifest = build_archive(tiny(), out)
    return out / manifest["sites"][0]["nac_dtm"]


def test_fill_takes_the_nac_in_the_voids_and_says_where_each_cell_came_from(tmp_path, tiny_nac):
    grid = Grid(Affine(0.5, 0, -80.0, 0, -0.5, 40.0), (160, 240), LOCAL)  # beyond the NAC
    dem = noisy_dem(
        tmp_path / "input.tif", grid=grid, void=lambda x, y: (np.hypot(x, y) < 15) | (x < -70)
    )
    figures = fill(dem, tiny_nac, tmp_path)
    filled, _ = read_dem(tmp_path / "dem.tif")
    with rasterio.open(tmp_path / "source.tif") as src:
        source = src.read(1)
        assert src.dtypes[0] == "uint8" and src.nodata == SOURCE_EMPTY
    original, _ = read_dem(dem)
    nac = resample_onto(tiny_nac, grid)
    assert np.array_equal(source == SOURCE_OHRC, np.isfinite(original))
    hole = ~np.isfinite(original)
    assert np.array_equal(source == SOURCE_NAC, hole & np.isfinite(nac))
    assert np.array_equal(source == SOURCE_EMPTY, hole & ~np.isfinite(nac))
    assert (source == SOURCE_EMPTY).sum() > 100  # west of the NAC DTM's extent
    assert np.allclose(filled[source == SOURCE_NAC], nac[source == SOURCE_NAC], atol=1e-3)
    assert np.allclose(filled[source == SOURCE_OHRC], original[source == SOURCE_OHRC])
    assert figures["nac_fraction"] == pytest.approx((source == SOURCE_NAC).mean())
    assert figures["nac_fraction"] > 0 and figures["warnings"] == []
    passed = fill(dem, None, tmp_path)
    assert "skipped" in passed and passed["nac_fraction"] == 0.0


def test_ohrc_mosaic_command_puts_the_first_dem_on_top(tmp_path, capsys):
    first = noisy_dem(tmp_path / "first.tif", seed=5, void=lambda x, y: x > 20)
    second = noisy_dem(tmp_path / "second.tif", bias=1.0, seed=6)
    out = tmp_path / "m.tif"
    assert main(["mosaic", str(out), str(first), str(second), "--blend-px", "6", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert [e["path"] for e in figures["inputs"]] == [str(first), str(second)]
    assert figures["blend_px"] == 6 and figures["seams"][0]["input"] == str(first)
    heights, _ = read_dem(out)
    assert np.nanmean(heights[:, :60] - read_dem(first)[0][:, :60]) == pytest.approx(0, abs=1e-3)
    assert main(["mosaic", str(out), str(tmp_path / "absent.tif")]) == 2
    assert "no such DEM" in capsys.readouterr().err
