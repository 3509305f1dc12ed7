"""``ohrc bench align``: coregistration of synthetic OHRC-like DEMs onto a NAC-like DTM with
injected offsets, ours beside xDEM's Nuth and Kaab + ICP pipeline on the same inputs.

A case: a truth terrain (fractal relief and craters, 2 m posting), a NAC-like DTM made
from it (pipeline.synthetic.reference: noise, voids, equirectangular CRS), and a DEM of a
square of it at OHRC posting with sub-NAC detail, noise and voids, displaced by a known
rigid transform (the *injection*, 4 x 4 in the map frame: x east, y north, z height, m).
A method's residual is what remains of the injection after its estimate: the displacement
``estimate @ injection`` leaves at the corners of the DEM's true footprint, split into its
horizontal and vertical parts (m; the largest over the corners).
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter
from scipy.spatial.transform import Rotation

from pipeline.coreg.coarse_search import CoarseShift
from pipeline.coreg.steps import (
    AlignmentRejected,
    Elevation,
    grid_points,
    transform_elevation,
    transform_points,
    translation,
)
from pipeline.geometry.profile import bilinear
from pipeline.stages.align import default_pipeline, reference_around
from pipeline.synthetic.reference import write_nac_dtm
from pipeline.synthetic.scenario import NacSpec
from pipeline.synthetic.terrain import Terrain, TerrainSpec, fractal_surface, make_terrain

LON, LAT = 25.0, -13.0
"""Where the synthetic site lies (deg; the NAC is equirectangular there)."""
ROTATION_AXIS = np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81])
"""The axis (map frame) of injected rotations: mostly a heading, with some tilt."""


def site_terrain(size_m: float, seed: int = 3) -> Terrain:
    """A truth terrain of ``size_m`` square at 2 m posting: fractal relief and craters of
    10 m and more (no boulders, which a 2 m DTM does not resolve)."""
    return make_terrain(
        TerrainSpec(
            size_m=size_m,
            posting_m=2.0,
            seed=seed,
            crater_min_diameter_m=10.0,
            boulder_coefficient=0.0,
        ),
        LON,
        LAT,
    )


def write_reference(
    terrain: Terrain, path: Path, seed: int = 1, noise_m: float = 0.4, void_fraction: float = 0.04
) -> Path:
    """A NAC-like DTM of the terrain at 2 m (noise, voids, equirectangular CRS, NAC no-data)."""
    write_nac_dtm(
        terrain, NacSpec(2.0, noise_m, void_fraction), LAT, path, np.random.default_rng(seed)
    )
    return path


def injection(
    dx: float, dy: float, dz: float, rotation_deg: float, pivot: tuple[float, float] = (0.0, 0.0)
) -> np.ndarray:
    """The 4 x 4 transform of a rotation of ``rotation_deg`` about ``ROTATION_AXIS``
    through ``pivot`` (map x, y at height 0), then a translation (dx, dy, dz) m."""
    rotation = np.eye(4)
    rotation[:3, :3] = Rotation.from_rotvec(np.radians(rotation_deg) * ROTATION_AXIS).as_matrix()
    centre = translation(*pivot)
    return translation(dx, dy, dz) @ centre @ rotation @ np.linalg.inv(centre)


@dataclass(frozen=True)
class Case:
    """A displaced DEM: its moved map points (N, 3), the true corners of its footprint
    (4, 3), the injection, and its posting (m)."""

    points: np.ndarray
    corners: np.ndarray
    injected: np.ndarray
    posting_m: float

    def elevation(self, crs: str) -> Elevation:
        """The displaced DEM gridded as the grid stage does (radius of one posting)."""
        return grid_points(self.points, self.posting_m, crs)


def displaced_dem(
    terrain: Terrain,
    centre: tuple[float, float],
    size_m: float,
    posting_m: float,
    injected: np.ndarray,
    noise_m: float = 0.05,
    detail_m: float = 0.0,
    void_fraction: float = 0.0,
    seed: int = 2,
) -> Case:
    """The DEM of a ``size_m`` square centred on ``centre`` (map m) at ``posting_m``: truth
    heights (bilinear) plus fractal detail of ``detail_m`` RMS at wavelengths below about
    20 m (what the NAC hardly sees, and no tilt or bow of the whole DEM),
    white noise of ``noise_m`` RMS, blob-shaped voids over ``void_fraction``; its points
    moved by ``injected``."""
    rng = np.random.default_rng(seed)
    n = int(round(size_m / posting_m))
    offsets = (np.arange(n) - n / 2 + 0.5) * posting_m
    x, y = np.meshgrid(centre[0] + offsets, centre[1] - offsets)
    col, row = ~terrain.transform @ (x, y)
    heights = bilinear(terrain.heights.astype(np.float64), col - 0.5, row - 0.5)
    if detail_m:  # fractal relief minus its Gaussian blur of sigma 4 m
        detail = fractal_surface(n, posting_m, 0.85, 10.0, rng)
        detail -= gaussian_filter(detail, 4.0 / posting_m)
        heights = heights + detail * (detail_m / max(float(detail.std()), 1e-12))
    heights = heights + rng.normal(0.0, noise_m, heights.shape)
    keep = np.ones(heights.shape, bool)
    if void_fraction:
        field = gaussian_filter(rng.standard_normal(heights.shape), n / 64)
        keep = field <= np.quantile(field, 1.0 - void_fraction)
    true = np.column_stack([x[keep], y[keep], heights[keep]])
    corner_index = [(0, 0), (0, n - 1), (n - 1, n - 1), (n - 1, 0)]
    corners = np.array([[x[i, j], y[i, j], heights[i, j]] for i, j in corner_index])
    return Case(transform_points(true, injected), corners, injected, posting_m)


def residual(estimate: np.ndarray, case: Case) -> dict[str, float]:
    """Largest horizontal and vertical displacement (m) that ``estimate @ injected``
    leaves at the true corners of the DEM."""
    left = transform_points(case.corners, estimate @ case.injected) - case.corners
    return {
        "horizontal_m": float(np.hypot(left[:, 0], left[:, 1]).max()),
        "vertical_m": float(np.abs(left[:, 2]).max()),
    }


DEM_CELLS, DEM_POSTING_M = 2048, 0.25
"""The OHRC-like DEM of the benchmark: 2048 x 2048 cells at 0.25 m (512 m square)."""
SEARCH = 3000.0
CASES = {  # name: true centre of the DEM (map m), injected shift (m)
    "2km": ((-1000.0, -1000.0), (1414.2, 1414.2, 100.0)),
    "20m": ((800.0, -600.0), (14.1, 14.1, 100.0)),
}
"""Each case also carries an injected rotation of 0.05 deg."""


def run(work: Path | None = None) -> dict:
    """Build the site, then per case align with ours and with xDEM (raw, and for the
    2 km case also seeded with our coarse shift); residuals against the truth, seconds."""
    work = Path(work or tempfile.mkdtemp(prefix="ohrc-bench-align-"))
    work.mkdir(parents=True, exist_ok=True)
    terrain = site_terrain(5200.0)
    nac = write_reference(terrain, work / "nac.tif")
    figures: dict = {
        "dem": f"{DEM_CELLS} x {DEM_CELLS} at {DEM_POSTING_M} m, detail 0.15 m, "
        "noise 0.1 m, 5 % voids",
        "reference": "2 m, noise 0.4 m, 4 % voids",
        "cases": {},
    }
    for name, (centre, shift) in CASES.items():
        case = displaced_dem(
            terrain,
            centre,
            DEM_CELLS * DEM_POSTING_M,
            DEM_POSTING_M,
            injection(*shift, rotation_deg=0.05, pivot=centre),
            noise_m=0.1,
            detail_m=0.15,
            void_fraction=0.05,
        )
        dem = case.elevation(terrain.crs)
        figures["cases"][name] = _compare(case, dem, nac, seeded=name == "2km")
    return figures


def _compare(case: Case, dem: Elevation, nac: Path, seeded: bool) -> dict:
    """Ours and xDEM on one case: residual (m) and seconds each, and the ratios."""
    clock = _Clock()
    reference = reference_around(nac, dem.grid, SEARCH)
    out: dict = {"reference_seconds": clock.lap()["seconds"]}
    ours = default_pipeline(SEARCH)
    try:
        ours.fit(reference, dem)
        out["ours"] = {
            **residual(ours.fitted(), case),
            **clock.lap(),
            "coarse_confidence": ours.figures["coarse"]["confidence"],
        }
    except AlignmentRejected as exc:
        out["ours"] = {"failed": str(exc), **clock.lap()}
    out["xdem"] = _xdem(reference, dem, case, np.eye(4))
    if seeded:
        clock = _Clock()
        coarse = CoarseShift(SEARCH).fit(reference, dem)
        spent = clock.lap()
        matrix = coarse.fitted()
        entry = _xdem(reference, transform_elevation(dem, matrix), case, matrix)
        for key in spent:
            entry[key] = entry.get(key, 0.0) + spent[key]
        out["xdem_seeded_by_our_coarse_step"] = entry
    base = out["ours"]
    for key in [k for k in out if k.startswith("xdem")]:
        if "failed" not in base and "horizontal_m" in out[key]:
            out[key]["ours_over_xdem"] = {
                q: base[q] / out[key][q] if out[key][q] else None
                for q in ("horizontal_m", "vertical_m", "seconds", "cpu_seconds")
            }
    return out


def _xdem(reference: Elevation, dem: Elevation, case: Case, prior: np.ndarray) -> dict:
    """xDEM's NuthKaab + ICP fitted on the same reference and DEM; its matrices composed
    about their centroids into one map-frame transform, after ``prior``."""
    try:
        import xdem
    except ImportError as exc:
        return {"skipped": f"xdem is not importable ({exc}): pip install xdem"}
    nodata = -9999.0

    def as_dem(elevation: Elevation):
        return xdem.DEM.from_array(
            np.where(np.isfinite(elevation.heights), elevation.heights, nodata).astype(np.float32),
            elevation.grid.transform,
            elevation.grid.crs,
            nodata=nodata,
        )

    clock = _Clock()
    pipeline = xdem.coreg.NuthKaab() + xdem.coreg.ICP()
    try:
        pipeline.fit(as_dem(reference), as_dem(dem), random_state=0)
    except Exception as exc:  # xDEM raises assorted errors when it cannot converge
        return {"failed": f"{type(exc).__name__}: {exc}", **clock.lap()}
    spent = clock.lap()
    total = prior
    for step in pipeline.pipeline:
        centroid = step.meta["outputs"]["affine"].get("centroid")
        about = translation(*centroid) if centroid is not None else np.eye(4)
        total = about @ step.to_matrix() @ np.linalg.inv(about) @ total
    return {**residual(total, case), **spent}


class _Clock:
    """Wall and process CPU seconds since the last lap (the machine may be shared)."""

    def __init__(self) -> None:
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def lap(self) -> dict[str, float]:
        wall, cpu = time.perf_counter(), time.process_time()
        spent = {"seconds": wall - self.wall, "cpu_seconds": cpu - self.cpu}
        self.wall, self.cpu = wall, cpu
        return spent


def table(figures: dict) -> str:
    """The figures as a readable table: one row per case and method."""
    lines = [
        f"DEM {figures['dem']}; reference {figures['reference']}",
        f"{'case':<5} {'method':<31} {'horiz. m':>9} {'vert. m':>8} {'wall s':>7} "
        f"{'cpu s':>6}  ours/xDEM (horiz., vert., wall, cpu)",
    ]
    for name, methods in figures["cases"].items():
        for method, entry in methods.items():
            if not isinstance(entry, dict):
                continue
            if "horizontal_m" not in entry:
                reason = entry.get("failed") or entry["skipped"]
                lines.append(f"{name:<5} {method:<31} not aligned: {reason[:100]}")
                continue
            ratios = entry.get("ours_over_xdem") or {}
            ratio = ", ".join(f"{v:.3g}" if v is not None else "-" for v in ratios.values())
            lines.append(
                f"{name:<5} {method:<31} {entry['horizontal_m']:>9.3f} "
                f"{entry['vertical_m']:>8.3f} {entry['seconds']:>7.1f} "
                f"{entry['cpu_seconds']:>6.1f}  {ratio}"
            )
        lines.append(
            f"{name:<5} {'(building the reference: ours and xDEM)':<31} "
            f"{'':>18} {methods['reference_seconds']:>7.1f}"
        )
    return "\n".join(lines)
