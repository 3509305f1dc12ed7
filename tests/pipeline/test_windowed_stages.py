"""The stages after grid by bands (docs/architecture.md, Tiles): statistics gathered band by
band equal the whole array's (the median-based ones on every k-th value), the footprint's
hull gathered by bands is the whole mask's, mosaic and validate on many bands give the
rasters of one band bit for bit and the same figures, and their numpy memory (tracemalloc)
stays a small fraction of the DEM's size; the report's hazards and the void causes' shadow
windows by bands are one band's."""

from __future__ import annotations

import math
import tracemalloc
from pathlib import Path

import cv2
import numpy as np
import pytest
import rasterio
from affine import Affine

from pipeline.formats import dtm, raster
from pipeline.formats.raster import Footprint, Grid, read_dem, valid_footprint, write_dem
from pipeline.geometry import stats
from pipeline.geometry.stats import Summary, difference_stats, nmad
from pipeline.matching.shadow_edges import touches
from pipeline.pipelines import report
from pipeline.stages import validate as validate_stage
from pipeline.stages.mosaic import mosaic
from pipeline.stages.validate import validate
from pipeline.stages.voids import near_shadow

LOCAL = "+proj=stere +lat_0=-13 +lon_0=25 +k=1 +x_0=0 +y_0=0 +R=1737400 +units=m +no_defs"
EXACT = ("count", "bias", "rmse", "std", "min", "max")


def relief(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Smooth relief (m) in local map metres."""
    return 4.0 * np.sin(x / 11.0) * np.cos(y / 7.0) + 0.03 * x - 1500.0


def write_pair(folder: Path, size: int, seed: int = 0) -> tuple[Path, Path, Path]:
    """Two DEMs of ``size`` cells square at 0.5 m (the first with a round hole and a ragged
    western edge, the second 0.4 m higher) and a NAC at 2 m around them (m)."""
    grid = Grid(Affine(0.5, 0, -size / 4, 0, -0.5, size / 4), (size, size), LOCAL)
    x, y = grid.centres()
    noise = np.random.default_rng(seed).normal(0, 0.1, (2, size, size))
    top = relief(x, y) + noise[0]
    top[(np.hypot(x, y) < size / 16) | (x < -size / 5 + 3 * np.sin(y))] = np.nan
    write_dem(top, grid, folder / "top.tif")
    write_dem(relief(x, y) + 0.4 + noise[1], grid, folder / "low.tif")
    nac = Grid(Affine(2.0, 0, -size / 4 - 20, 0, -2.0, size / 4 + 20), (size // 4 + 20,) * 2, LOCAL)
    write_dem(relief(*nac.centres()), nac, folder / "nac.tif")
    return folder / "top.tif", folder / "low.tif", folder / "nac.tif"


def run_both(folder: Path, paths: tuple[Path, Path, Path]) -> dict:
    """Mosaic and validate of the pair into ``folder``: their figures."""
    top, low, nac = paths
    folder.mkdir()
    return {
        "mosaic": mosaic([(top, 2), (low, 1)], folder / "m.tif", nac=nac),
        "validate": validate(top, nac, folder, error=low),
    }


def same_figures(a: object, b: object, rel: float = 1e-9) -> None:
    """Equal figures, floats within ``rel``; file paths only by name."""
    if isinstance(a, dict):
        assert set(a) == set(b)
        for key in a:
            same_figures(a[key], b[key], rel)
    elif isinstance(a, list):
        assert len(a) == len(b)
        for u, v in zip(a, b):
            same_figures(u, v, rel)
    elif isinstance(a, float):
        assert b == pytest.approx(a, rel=rel, abs=1e-12)
    elif isinstance(a, str) and "/" in a:
        assert Path(a).name == Path(b).name
    else:
        assert a == b


def test_a_summary_by_bands_is_the_whole_arrays_and_samples_every_kth_value(monkeypatch):
    d = np.random.default_rng(1).normal(0.3, 0.2, (500, 300))
    d[np.random.default_rng(2).random(d.shape) < 0.2] = np.nan
    whole = difference_stats(d)
    banded = Summary(d.size)
    for row in range(0, 500, 37):
        banded.add(d[row : row + 37])
    assert banded.stats() == pytest.approx(whole, rel=1e-12)
    monkeypatch.setattr(stats, "SAMPLE_VALUES", 1000)
    sampled = Summary(d.size)
    for row in range(0, 500, 37):
        sampled.add(d[row : row + 37])
    k = math.ceil(d.size / 1000)
    assert np.array_equal(sampled.sample(), d[np.isfinite(d)][::k])
    figures = sampled.stats()
    assert {key: figures[key] for key in EXACT} == pytest.approx(
        {key: whole[key] for key in EXACT}, rel=1e-12
    )
    assert figures["nmad"] == pytest.approx(nmad(d), rel=0.1)
    assert figures["median"] == pytest.approx(whole["median"], abs=0.02)


def test_the_footprint_by_bands_is_the_closed_hull_of_the_valid_cells():
    rng = np.random.default_rng(3)
    for _ in range(40):
        valid = np.zeros((90, 70), bool)
        for r, c, h, w in rng.integers(0, 60, (4, 4)):
            valid[r : r + h // 3 + 1, c : c + w // 3 + 1] = True
        valid &= rng.random(valid.shape) > 0.5
        whole = valid_footprint(valid)
        footprint = Footprint()
        for row in range(0, 90, 13):
            footprint.add(row, valid[row : row + 13])
        bands = [footprint.mask(row, valid[row : row + 13]) for row in range(0, 90, 13)]
        assert np.array_equal(np.concatenate(bands), whole)
        rows, cols = np.nonzero(valid)
        hull = cv2.convexHull(np.column_stack([cols, rows]).astype(np.int32))
        if len(hull) < 3:
            continue
        for r, c in rng.integers(0, (90, 70), (200, 2)):
            inside = cv2.pointPolygonTest(hull, (float(c), float(r)), False) >= 0
            assert whole[r, c] == (inside or valid[r, c])


def test_mosaic_and_validate_by_many_bands_equal_one_band(tmp_path, monkeypatch):
    paths = write_pair(tmp_path, 160)
    one = run_both(tmp_path / "one", paths)
    monkeypatch.setattr(raster, "BAND_CELLS", 2000)  # 12 rows a band, 4 for the mosaic
    many = run_both(tmp_path / "many", paths)
    same_figures(one, many)
    for name in ("m.tif", "m_source.tif", "m_weight.tif", "difference.tif"):
        a, b = (read_dem(tmp_path / run / name)[0] for run in ("one", "many"))
        assert np.array_equal(a, b, equal_nan=True), name
    assert many["mosaic"]["seams"][0]["zone_pairs"] > 1000
    assert many["validate"]["native"]["count"] > 15000


def test_mosaic_and_validate_hold_their_numpy_memory_to_a_few_bands(tmp_path, monkeypatch):
    size = 1600
    paths = write_pair(tmp_path, size)
    whole_bytes = size * size * 8  # one float64 copy of the DEM (the old code held several)
    for module, name in (
        (dtm, "WINDOW_PIXELS"),
        (raster, "BAND_CELLS"),
        (stats, "SAMPLE_VALUES"),
        (validate_stage, "OFFSET_CELLS"),
        (validate_stage, "FIT_CELLS"),
    ):
        monkeypatch.setattr(module, name, 40_000)
    top, low, nac = paths
    peaks = {}
    for name, call in (
        ("mosaic", lambda: mosaic([(top, 2), (low, 1)], tmp_path / "m.tif", nac=nac)),
        ("validate", lambda: validate(top, nac, tmp_path, error=low)),
    ):
        tracemalloc.start()
        figures = call()
        peaks[name] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert not figures["warnings"], figures["warnings"]
    # what remains is a few bands' windows (37 rows for the mosaic: 8 rows, the row above
    # and the blending halo), the bounded samples, and the profiles' reads of
    # pipeline.geometry.profile.WINDOW_CELLS squared cells (5 MB whatever the DEM's size)
    assert peaks["mosaic"] < 0.4 * whole_bytes, peaks
    assert peaks["validate"] < 0.4 * whole_bytes, peaks


def test_the_reports_hazards_by_bands_equal_one_band(tmp_path, monkeypatch):
    grid = Grid(Affine(0.25, 0, 0, 0, -0.25, 0), (400, 300), LOCAL)
    x, y = grid.centres()
    heights = relief(x, y) + np.random.default_rng(4).normal(0, 0.1, grid.shape)
    heights[np.hypot(x - 30, y + 50) < 10] = np.nan
    write_dem(heights, grid, tmp_path / "dem.tif")
    one = report.hazards(tmp_path / "dem.tif")
    monkeypatch.setattr(raster, "BAND_CELLS", 3000)  # 10 rows, under the 21-cell window
    many = report.hazards(tmp_path / "dem.tif")
    assert np.array_equal(one["codes"], many["codes"])
    same_figures(one["baselines"], many["baselines"])
    assert one["fractions"] == many["fractions"] and 0 < one["fractions"]["safe"] < 1
    monkeypatch.setattr(report, "PLOT_CELLS", 20_000)
    shown = report.hazards(tmp_path / "dem.tif")["codes"]
    assert np.array_equal(shown, one["codes"][::3, ::3])


def test_shadow_windows_by_bands_equal_the_dilated_whole_chip(tmp_path, monkeypatch):
    chip = np.random.default_rng(5).uniform(0.2, 1.0, (120, 90)).astype(np.float32)
    chip[np.random.default_rng(6).random(chip.shape) < 0.01] = 0.05
    chip[40:44, :] = np.nan  # no data counts as lit
    with rasterio.open(
        tmp_path / "left.tif", "w", driver="GTiff", width=90, height=120, count=1, dtype="float32"
    ) as dst:
        dst.write(chip, 1)
    rows, cols = np.divmod(np.arange(0, chip.size, 7), 90)
    whole = touches(np.nan_to_num(chip, nan=1.0) <= 0.1, 3)[rows, cols]
    monkeypatch.setattr(raster, "BAND_CELLS", 900)  # 10 rows a band
    banded = near_shadow(tmp_path / "left.tif", rows, cols, 0.1, {"ncc_radius": 3})
    assert np.array_equal(banded, whole) and 0.1 < whole.mean() < 0.9
