"""Validation figures on synthetic DEMs with known injected bias, noise, voids and shift
(closed forms), the no-NAC and bad-NAC cases, and agreement with CNES demcompare.

demcompare installs top-level ``tests`` and ``report`` packages that would shadow this
project's, so it lives beside Pandora in the benchmark environment ``.venv-bench`` (or the
interpreter named by ``OHRC_DEMCOMPARE_PYTHON``) and runs there in a subprocess."""

from __future__ import annotations

import csv
import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from affine import Affine
from pyproj import Transformer

from pipeline.formats.dtm import DtmError
from pipeline.formats.raster import Grid, read_dem, resample_onto, write_dem
from pipeline.stages.dems import reference_of
from pipeline.stages.validate import validate

LOCAL = "+proj=stere +lat_0=-13 +lon_0=25 +k=1 +x_0=0 +y_0=0 +R=1737400 +units=m +no_defs"
EQC = "+proj=eqc +lat_ts=-13 +lat_0=0 +lon_0=0 +x_0=0 +y_0=0 +R=1737400 +units=m +no_defs"
LONLAT = "+proj=longlat +R=1737400 +no_defs"
DEM_GRID = Grid(Affine(0.5, 0, -50.0, 0, -0.5, 50.0), (200, 200), LOCAL)
BIAS, SIGMA, HOLE_M = 0.4, 0.15, 10.0
BUMPS = np.column_stack(
    [
        np.random.default_rng(7).uniform(-90, 90, (60, 2)),
        np.random.default_rng(8).uniform(3, 10, 60),
        np.random.default_rng(9).uniform(-3, 3, 60),
    ]
)
DEMCOMPARE = Path(
    os.environ.get("OHRC_DEMCOMPARE_PYTHON")
    or Path(__file__).resolve().parents[2] / ".venv-bench/bin/python"
)


def relief(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A tilted plane with Gaussian hills and hollows (m), local map metres."""
    z = 0.02 * x - 0.01 * y - 1500.0
    for bx, by, s, a in BUMPS:
        z = z + a * np.exp(-((x - bx) ** 2 + (y - by) ** 2) / (2 * s * s))
    return z


def eqc_grid(posting: float, half_m: float, east_m: float = 0.0) -> Grid:
    """A north-up equirectangular grid centred on the site (plus ``east_m``)."""
    cx = np.radians(25.0) * 1737400 * np.cos(np.radians(13.0)) + east_m
    cy = np.radians(-13.0) * 1737400
    size = int(round(2 * half_m / posting))
    return Grid(Affine(posting, 0, cx - half_m, 0, -posting, cy + half_m), (size, size), EQC)


def write_nac(path: Path, grid: Grid, void_fraction: float = 0.0) -> Path:
    x, y = grid.centres()
    lx, ly = Transformer.from_crs(grid.crs, LOCAL, always_xy=True).transform(x, y)
    heights = relief(np.asarray(lx), np.asarray(ly))
    if void_fraction:
        heights[np.random.default_rng(3).random(grid.shape) < void_fraction] = np.nan
    write_dem(heights, grid, path)
    return path


def write_ohrc(path: Path, shift=(0.0, 0.0), seed: int = 0) -> Path:
    x, y = DEM_GRID.centres()
    heights = (
        relief(x - shift[0], y - shift[1])
        + BIAS
        + np.random.default_rng(seed).normal(0, SIGMA, DEM_GRID.shape)
    )
    heights[np.hypot(x - 10, y) < HOLE_M] = np.nan
    write_dem(heights, DEM_GRID, path)
    return path


@pytest.fixture(scope="module")
def pair(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("pair")
    error = 0.05 + 0.02 * (np.indices(DEM_GRID.shape).sum(axis=0) % 2)  # mean 0.06, std 0.01
    write_dem(error, DEM_GRID, folder / "error.tif")
    return {
        "dem": write_ohrc(folder / "dem.tif"),
        "error": folder / "error.tif",
        "nac": write_nac(folder / "nac.tif", eqc_grid(2.0, 80.0)),
        "folder": folder,
    }


@pytest.fixture(scope="module")
def figures(pair, tmp_path_factory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("validate")
    return validate(pair["dem"], pair["nac"], out, error=pair["error"]), out


def test_native_figures_recover_the_injected_bias_and_noise(figures):
    native = figures[0]["native"]
    assert native["bias"] == pytest.approx(BIAS, abs=0.005)
    assert native["median"] == pytest.approx(BIAS, abs=0.005)
    assert native["std_after_bias_removal"] == pytest.approx(SIGMA, rel=0.02)
    assert native["rmse"] == pytest.approx(np.hypot(BIAS, SIGMA), rel=0.01)
    assert native["nmad"] == pytest.approx(SIGMA, rel=0.03)
    assert native["le90"] == pytest.approx(BIAS + 1.2816 * SIGMA, abs=0.01)  # |d| ~ d here
    assert native["le90_after_bias_removal"] == pytest.approx(1.6449 * SIGMA, rel=0.03)
    assert figures[0]["warnings"] == []
    assert "source study" in figures[0]["definitions"]["std_after_bias_removal"]


def test_figures_at_the_nac_posting_average_sixteen_cells(figures):
    coarse = figures[0]["nac_posting"]
    assert coarse["posting_m"] == 2.0
    assert coarse["bias"] == pytest.approx(BIAS, abs=0.01)
    assert coarse["nmad"] == pytest.approx(SIGMA / 4, rel=0.12)  # mean of 16 noises


def test_void_fractions_and_triangulation_error_match_their_closed_forms(figures):
    f = figures[0]
    assert f["void_fraction"] == pytest.approx(np.pi * HOLE_M**2 / 100.0**2, rel=0.02)
    assert f["void_fraction"] == pytest.approx(f["void_fraction_grid"])  # corners are valid
    assert not f["void_fraction_high"]
    inner = np.pi * (HOLE_M - np.sqrt(2)) ** 2 / 100.0**2  # NAC cells wholly in the hole
    assert inner * 0.9 < f["nac_posting"]["void_fraction"] < np.pi * HOLE_M**2 / 100.0**2
    assert f["triangulation_error"]["mean_m"] == pytest.approx(0.06)
    assert f["triangulation_error"]["std_m"] == pytest.approx(0.01)


def test_difference_raster_is_ohrc_minus_nac_on_the_ohrc_grid(figures, pair):
    difference, grid = read_dem(figures[1] / "difference.tif")
    dem, _ = read_dem(pair["dem"])
    assert grid.shape == DEM_GRID.shape
    expected = dem - resample_onto(pair["nac"], DEM_GRID)
    assert np.allclose(difference, expected, atol=1e-4, equal_nan=True)
    saved = json.loads((figures[1] / "figures.json").read_text())
    assert saved["native"]["rmse"] == figures[0]["native"]["rmse"]


def test_horizontal_offset_recovers_an_injected_shift(pair, tmp_path):
    shifted = write_ohrc(tmp_path / "dem.tif", shift=(3.3, -1.7), seed=1)
    offset = validate(shifted, pair["nac"], tmp_path)["horizontal_offset"]
    assert offset["east_m"] == pytest.approx(3.3, abs=0.2)
    assert offset["north_m"] == pytest.approx(-1.7, abs=0.2)
    assert offset["confident"] and offset["confidence"] > 0.9
    aligned = validate(pair["dem"], pair["nac"], tmp_path / "..")["horizontal_offset"]
    assert aligned["magnitude_m"] < 0.2


def test_profiles_along_given_lonlat_transects(pair, tmp_path):
    to_lonlat = Transformer.from_crs(LOCAL, LONLAT, always_xy=True)
    lon, lat = to_lonlat.transform(np.array([-45.0, 45.0]), np.array([-30.0, -30.0]))
    line = {
        "type": "Feature",
        "properties": {"name": "south"},
        "geometry": {
            "type": "LineString",
            "coordinates": [[lo % 360, la] for lo, la in zip(lon, lat)],
        },
    }
    f = validate(pair["dem"], pair["nac"], tmp_path, transects=[line])
    (profile,) = f["profiles"]
    assert profile["name"] == "south" and profile["source"] == "spec"
    assert profile["figures"]["length_m"] == pytest.approx(90.0, abs=0.01)
    assert profile["figures"]["rmse"] == pytest.approx(np.hypot(BIAS, SIGMA), rel=0.1)
    with open(tmp_path / "profiles.csv") as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 181 and set(rows[0]) >= {"distance_m", "ohrc_m", "nac_m", "difference_m"}
    saved = json.loads((tmp_path / "profiles.json").read_text())
    assert len(saved[0]["rows"]) == 181


def test_automatic_transects_cross_the_relief(figures):
    lines = figures[0]["profiles"]
    assert [p["source"] for p in lines] == ["auto", "auto"]
    directions = [np.degrees(np.arctan2(*np.subtract(*p["vertices_m"])[::-1])) % 180 for p in lines]
    apart = abs(directions[0] - directions[1]) % 180
    assert min(apart, 180 - apart) >= 45
    assert all(p["figures"]["length_m"] > 60 for p in lines)


def test_without_a_nac_the_dem_is_still_described(pair, tmp_path):
    f = validate(pair["dem"], None, tmp_path, error=pair["error"])
    assert f["reference_dtm"] is None and "native" not in f
    assert "no reference_dtm" in f["warnings"][0]
    assert f["void_fraction"] > 0.03 and f["triangulation_error"]["mean_m"] == pytest.approx(0.06)
    assert not (tmp_path / "difference.tif").exists()


def test_a_mostly_void_or_distant_nac_is_warned_of_and_another_bodys_refused(pair, tmp_path):
    void = write_nac(tmp_path / "void.tif", eqc_grid(2.0, 80.0), void_fraction=0.85)
    f = validate(pair["dem"], void, tmp_path)
    assert any("mostly void" in w for w in f["warnings"]) and f["nac_void_over_dem"] > 0.5
    far = write_nac(tmp_path / "far.tif", eqc_grid(2.0, 80.0, east_m=10_000.0))
    (tmp_path / "far").mkdir()
    f = validate(pair["dem"], far, tmp_path / "far")
    assert any("does not overlap" in w for w in f["warnings"]) and "native" not in f
    assert not (tmp_path / "far" / "difference.tif").exists()
    earth = eqc_grid(2.0, 80.0)
    write_dem(
        np.zeros(earth.shape),
        Grid(earth.transform, earth.shape, EQC.replace("1737400", "6378137")),
        tmp_path / "earth.tif",
    )
    with pytest.raises(DtmError, match="another body"):
        reference_of({"reference_dtm": str(tmp_path / "earth.tif")})


DEMCOMPARE_SCRIPT = """
import json, sys
from demcompare import DemProcessing, StatsProcessing
from demcompare.dem_tools import load_dem, reproject_dems
from demcompare.img_tools import remove_nan_and_flatten
from demcompare.metric import Metric
for reference, dem in zip(sys.argv[1::2], sys.argv[2::2]):
    ref, sec = load_dem(reference), load_dem(dem)
    sec, ref, _ = reproject_dems(sec, ref, sampling_source="sec")
    diff = DemProcessing("alti-diff").process_dem(ref, sec)
    values = remove_nan_and_flatten(diff["image"].data)
    full = {name: float(Metric(name).compute_metric(values))
            for name in ("mean", "median", "rmse", "std", "nmad", "percentil_90")}
    stats = StatsProcessing({"remove_outliers": False}, dem=diff,
                            dem_processing_method="alti-diff").compute_stats()
    rounded = stats.get_classification_layer_stats("global")["stats_by_class"][0]
    print(json.dumps({"full": full, "count": int(values.size),
                      "rounded": {k: v for k, v in rounded.items() if k != "class_name"}}))
"""


@pytest.fixture(scope="module")
def agreement(pair, tmp_path_factory) -> dict[str, tuple[dict, dict]]:
    """Our native figures and demcompare's for the pair as it is (demcompare resamples the
    NAC) and with the NAC already on the DEM's grid; demcompare runs once for both."""
    if not DEMCOMPARE.is_file():
        pytest.skip(
            f"demcompare's environment not found at {DEMCOMPARE}: python3 -m venv "
            ".venv-bench && .venv-bench/bin/pip install demcompare==0.6.1"
        )
    folder = tmp_path_factory.mktemp("demcompare")
    same = folder / "nac_on_dem_grid.tif"
    write_dem(resample_onto(pair["nac"], DEM_GRID), DEM_GRID, same)
    cases = {"same_grid": same, "own_grid": pair["nac"]}
    arguments = [str(p) for reference in cases.values() for p in (reference, pair["dem"])]
    done = subprocess.run(
        [str(DEMCOMPARE), "-c", DEMCOMPARE_SCRIPT, *arguments],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=folder,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    theirs = [json.loads(line) for line in done.stdout.strip().splitlines()[-len(cases) :]]
    out = {}
    for (name, reference), result in zip(cases.items(), theirs):
        (folder / name).mkdir()
        out[name] = validate(pair["dem"], reference, folder / name)["native"], result
    return out


def check_agreement(ours: dict, theirs: dict, rel: float) -> None:
    """Matching definitions (module docstring of pipeline.stages.validate): demcompare's
    difference is reference minus DEM, its percentil_90 is our le90_after_bias_removal."""
    full = theirs["full"]
    assert theirs["count"] == ours["count"]
    for mine, their, sign in (
        ("bias", "mean", -1),
        ("median", "median", -1),
        ("rmse", "rmse", 1),
        ("std_after_bias_removal", "std", 1),
        ("nmad", "nmad", 1),
        ("le90_after_bias_removal", "percentil_90", 1),
    ):
        assert sign * full[their] == pytest.approx(ours[mine], rel=rel), mine
    rounded = theirs["rounded"]  # its statistics module rounds to 5 decimals
    assert rounded["rmse"] == pytest.approx(ours["rmse"], abs=1e-5)
    assert rounded["nbpts"] == ours["count"]


def test_demcompare_agrees_to_1e6_on_a_pair_sharing_one_grid(agreement):
    check_agreement(*agreement["same_grid"], rel=1e-6)


def test_demcompare_agrees_when_it_resamples_the_nac_itself(agreement):
    # both resample bilinearly with GDAL, demcompare in float32 (heights of -1500 m carry
    # 1e-4 m of rounding), we in float64: medians differ by 1e-4 relative, NMADs by 4e-4
    check_agreement(*agreement["own_grid"], rel=1e-3)
