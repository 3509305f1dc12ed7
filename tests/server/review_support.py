"""Support of the DEM review tests: DEMs of analytic surfaces in a local stereographic map,
reference DTMs of the same surfaces in another projection, and a job folder holding them.

Surfaces are functions of the DEM map's (x, y) metres, so a reference written in another
CRS evaluates the same function at its own cell centres taken into the DEM's map: a
reference that is aligned reproduces the DEM's values wherever the surface is smooth.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from affine import Affine
from fastapi.testclient import TestClient
from pyproj import Transformer
from rasterio.warp import transform_bounds
from sqlalchemy.orm import Session

from pipeline.fileio import write_json
from pipeline.formats.raster import Grid, write_dem
from pipeline.geometry.geodesy import local_crs
from server.jobs import queue

SITE = (25.0, -13.0)
"""Longitude, latitude (deg) of the test DEMs' centre."""
DEM_CRS = local_crs(*SITE)
REFERENCE_CRS = "+proj=eqc +lat_ts=-13 +lon_0=25 +R=1737400 +units=m +no_defs"
Surface = Callable[[np.ndarray, np.ndarray], np.ndarray]


def waves(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A smooth rolling surface (m): a slope, two waves of 60 and 90 m wavelength."""
    return (
        -1500.0
        + 0.05 * x
        - 0.02 * y
        + 5.0 * np.sin(2 * np.pi * x / 60.0)
        + 4.0 * np.cos(2 * np.pi * y / 90.0)
    )


def write_surface(
    path: Path, surface: Surface, grid: Grid, voids: np.ndarray | None = None
) -> Path:
    """A DEM COG of ``surface`` at the cell centres of ``grid`` (NaN where ``voids``)."""
    x, y = grid.centres()
    heights = surface(x, y)
    if voids is not None:
        heights = np.where(voids, np.nan, heights)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_dem(heights, grid, path)
    return path


def dem_grid(
    shape: tuple[int, int] = (200, 300),
    posting: float = 1.0,
    origin: tuple[float, float] = (-150.0, 100.0),
    crs: str = DEM_CRS,
) -> Grid:
    """A north-up grid with its top-left corner at ``origin`` (map metres)."""
    return Grid(Affine(posting, 0.0, origin[0], 0.0, -posting, origin[1]), shape, crs)


def write_reference(
    path: Path,
    surface: Surface,
    dem: Grid,
    posting: float = 1.0,
    crs: str = REFERENCE_CRS,
    margin_m: float = 20.0,
) -> Path:
    """A reference DTM in ``crs`` covering the DEM grid (plus a margin), holding
    ``surface`` evaluated at its cell centres mapped into the DEM's CRS."""
    rows, cols = dem.shape
    left, top = dem.transform.c - margin_m, dem.transform.f + margin_m
    right = dem.transform.c + cols * dem.posting_m + margin_m
    bottom = dem.transform.f - rows * dem.posting_m - margin_m
    west, south, east, north = transform_bounds(dem.crs, crs, left, bottom, right, top)
    shape = (int(np.ceil((north - south) / posting)), int(np.ceil((east - west) / posting)))
    grid = Grid(Affine(posting, 0.0, west, 0.0, -posting, north), shape, crs)
    x, y = grid.centres()
    dem_x, dem_y = Transformer.from_crs(crs, dem.crs, always_xy=True).transform(x, y)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_dem(surface(np.asarray(dem_x), np.asarray(dem_y)), grid, path)
    return path


@dataclass(frozen=True)
class JobDem:
    """A job whose grid stage produced ``dem`` and whose spec names ``reference``."""

    job_id: str
    dem_id: str
    dem: Path
    reference: Path
    reference_id: str
    grid: Grid


def ingest(client: TestClient, path: Path) -> str:
    """Catalogue a reference DTM through the API; its DEM id (``dtm:<id>``)."""
    assert client.post("/api/ingest", json={"paths": [str(path)]}).status_code == 200
    row = next(
        d for d in client.get("/api/reference-dtms").json() if Path(d["path"]) == path.resolve()
    )
    return f"dtm:{row['id']}"


def make_job_dem(
    client: TestClient,
    session: Session,
    data_dir: Path,
    archive: Path,
    surface: Surface = waves,
    reference_surface: Surface | None = None,
    grid: Grid | None = None,
    voids: np.ndarray | None = None,
) -> JobDem:
    """A job row, its folder with a finished grid stage (``dem.tif``, ``done.json``,
    ``job.json``), and its reference DTM (catalogued, named by the job's spec)."""
    grid = grid or dem_grid()
    reference = write_reference(archive / "nac.tif", reference_surface or surface, grid)
    reference_id = ingest(client, reference)
    spec = {
        "left": "left.xml",
        "right": "right.xml",
        "left_window": [0, 0, 100, 100],
        "reference_dtm": str(reference.resolve()),
    }
    job = queue.submit(session, spec, "ch2_left", "ch2_right")
    job_dir = data_dir / "jobs" / job.id
    dem = write_surface(job_dir / "60-grid" / "dem.tif", surface, grid, voids)
    write_json({"stage": "grid", "key": "test", "figures": {}}, job_dir / "60-grid" / "done.json")
    write_json(spec, job_dir / "job.json")
    return JobDem(job.id, f"job:{job.id}:grid", dem, reference, reference_id, grid)
