"""``ohrc bench windowed``: the peak resident memory and time of the mosaic and validate
stages (pipeline.stages.mosaic, pipeline.stages.validate) on a large synthetic DEM, to show
that they work by bands (docs/architecture.md, Tiles).

The inputs are made band by band (``CogWriter``), never whole: a DEM of ``size`` x ``size``
cells at 0.5 m in a local stereographic map of the Moon (sines of 40 to 400 m wavelength,
0.1 m of noise, round voids and a ragged western edge), its triangulation error raster, and
a NAC-like DTM at 2 m in an equirectangular map over the DEM and 100 m around it. Each
stage runs in a process of its own, whose peak resident memory (``ru_maxrss``) is
reported with its wall time.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from affine import Affine
from pyproj import Transformer

from pipeline.formats.raster import NODATA, CogWriter, Grid, band_grids, dem_values

SIZE = 20_000
"""Cells a side of the DEM (400 M cells at 0.5 m: a 10 km square)."""
POSTING_M, NAC_POSTING_M, NAC_MARGIN_M = 0.5, 2.0, 100.0
LOCAL = "+proj=stere +lat_0=-13 +lon_0=25 +k=1 +x_0=0 +y_0=0 +R=1737400 +units=m +no_defs"
EQC = "+proj=eqc +lat_ts=-13 +lat_0=0 +lon_0=0 +x_0=0 +y_0=0 +R=1737400 +units=m +no_defs"
STAGES = ("mosaic", "validate")


def relief(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Heights (m above the sphere) at local map metres (x east, y north)."""
    z = -1500.0 + 0.002 * x
    for wavelength, amplitude in ((400.0, 8.0), (130.0, 3.0), (40.0, 0.8)):
        k = 2 * np.pi / wavelength
        z = z + amplitude * np.sin(k * x + 0.3) * np.cos(0.8 * k * y)
    return z


def voids(x: np.ndarray, y: np.ndarray, half_m: float) -> np.ndarray:
    """Where the DEM has no height: round holes on a 1 km lattice, a ragged western edge."""
    hx, hy = (x % 1000.0) - 500.0, (y % 1000.0) - 500.0
    return (np.hypot(hx, hy) < 60.0) | (x < -half_m + 30.0 + 20.0 * np.sin(y / 50.0))


def write_raster(path: Path, grid: Grid, values: Any) -> None:
    """A float32 COG on ``grid`` written by bands: ``values(band grid, x, y)`` gives each
    band's heights (m, NaN = no data) from its cells' map coordinates."""
    with CogWriter(path, grid.shape, "float32", grid.transform, grid.crs, NODATA) as writer:
        for row, band in band_grids(grid):
            writer.write(row, dem_values(values(band, *band.centres())))


def make_inputs(work: Path, size: int = SIZE) -> dict[str, Path]:
    """The DEM, error and NAC rasters of the module docstring in ``work`` (kept)."""
    half = size * POSTING_M / 2
    grid = Grid(Affine(POSTING_M, 0, -half, 0, -POSTING_M, half), (size, size), LOCAL)
    paths = {name: work / f"{name}.tif" for name in ("dem", "error", "nac")}
    rng = np.random.default_rng(0)

    def dem(band: Grid, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        heights = relief(x, y) + rng.normal(0.0, 0.1, band.shape)
        return np.where(voids(x, y, half), np.nan, heights)

    if not paths["dem"].is_file():
        write_raster(paths["dem"], grid, dem)
    if not paths["error"].is_file():
        write_raster(paths["error"], grid, lambda band, x, y: 0.2 + 0.05 * np.abs(np.sin(x / 7)))
    if not paths["nac"].is_file():
        centre = Transformer.from_crs(LOCAL, EQC, always_xy=True).transform(0.0, 0.0)
        side = int(np.ceil(2 * (half + NAC_MARGIN_M) / NAC_POSTING_M))
        west, north = centre[0] - side * NAC_POSTING_M / 2, centre[1] + side * NAC_POSTING_M / 2
        nac = Grid(Affine(NAC_POSTING_M, 0, west, 0, -NAC_POSTING_M, north), (side, side), EQC)
        to_local = Transformer.from_crs(EQC, LOCAL, always_xy=True)
        write_raster(paths["nac"], nac, lambda band, x, y: relief(*to_local.transform(x, y)))
    return paths


def stage(name: str, work: Path) -> dict[str, Any]:
    """Run one stage's function on the inputs in ``work``; its figures."""
    paths = {key: work / f"{key}.tif" for key in ("dem", "error", "nac")}
    out = work / name
    out.mkdir(exist_ok=True)
    if name == "mosaic":
        from pipeline.stages.mosaic import mosaic

        return mosaic([(paths["dem"], 1.0)], out / "dem.tif", nac=paths["nac"])
    from pipeline.stages.validate import validate

    return validate(paths["dem"], paths["nac"], out, error=paths["error"])


def measured(name: str, work: Path) -> dict[str, Any]:
    """Wall seconds and peak resident memory (GB) of ``stage`` in a process of its own."""
    code = (
        "import sys; from pathlib import Path; from pipeline.bench.windowed import stage; "
        "stage(sys.argv[1], Path(sys.argv[2]))"
    )
    start = time.perf_counter()
    process = subprocess.Popen([sys.executable, "-c", code, name, str(work)])
    _, status, usage = os.wait4(process.pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"bench windowed: the {name} stage failed (status {status})")
    return {
        "seconds": round(time.perf_counter() - start, 1),
        "peak_rss_gb": round(usage.ru_maxrss * 1024 / 1e9, 3),  # ru_maxrss is in KiB
    }


def run(work: Path | None = None, size: int = SIZE) -> dict[str, Any]:
    """Make the inputs (reused when ``work`` has them) and measure each stage."""
    work = Path(work or tempfile.mkdtemp(prefix="ohrc-bench-windowed-"))
    work.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    make_inputs(work, size)
    figures: dict[str, Any] = {
        "size": [size, size],
        "dem_gb_float64": size * size * 8 / 1e9,
        "inputs_seconds": round(time.perf_counter() - start, 1),
    }
    for name in STAGES:
        figures[name] = measured(name, work)
    (work / "figures.json").write_text(json.dumps(figures, indent=2))
    return figures
