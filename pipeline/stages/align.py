"""Stage align: the gridded DEM onto the reference NAC DTM by a rigid transform
(docs/architecture.md, Stages).

The reference is read around the DEM (``reference_around``; a DEM larger than ``FIT_CELLS``
is fitted on its average onto a coarser grid), the default coregistration
(``default_pipeline``: pipeline.coreg.coarse_search.CoarseShift, then pipeline.coreg.steps's
VerticalShift and ICP) is fitted, and the triangulated point cloud, moved by the fitted
transform, is gridded again by the grid stage (``regrid``). The transform goes to
transform.json as a 4 x 4 matrix on column vectors (x, y, z, 1) in the DEM's local map frame
(pipeline.coreg.steps). When a step rejects its fit (``AlignmentRejected``), the stage keeps the
unaligned DEM and says why in its figures.

With ``align_repass`` (the source study's ICP-informed re-pass) the transform corrects the
cameras instead: its best rigid fit in the body-fixed frame (``pipeline.geometry.rigid.kabsch`` of a
sample of the cloud before and after the move; its misfit is reported) carries both
adjusted cameras (cameras.json), the stereo disparities are triangulated again through
them and gridded with a wider search radius (``repass_search_radius_m``, default twice the
grid stage's): ``repass`` reports the completeness (valid share of the DEM's footprint)
before (the grid stage's DEM) and after, and how far the re-triangulated cloud lies from
the moved one.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import rasterio
from pyproj import Transformer
from rasterio.warp import transform_bounds
from rasterio.windows import from_bounds

from pipeline.camera.surface import MOON_LONLAT
from pipeline.coreg.coarse_search import SEARCH_M, CoarseShift
from pipeline.coreg.steps import (
    ICP,
    AlignmentRejected,
    CoregPipeline,
    Elevation,
    VerticalShift,
    lattice_grid,
    rotation_deg,
)
from pipeline.errors import OhrcError
from pipeline.fileio import write_json
from pipeline.formats.dtm import read_dtm_info
from pipeline.formats.raster import Grid, footprint_void_fraction, read_dem, resample_onto
from pipeline.geometry.rigid import kabsch
from pipeline.geometry.stats import difference_stats
from pipeline.parameters import Parameter
from pipeline.stage import StageContext, read_finished
from pipeline.stages.cameras import triangulate_tile
from pipeline.stages.dems import FIT_CELLS, pass_through
from pipeline.stages.tiled_grid import MapMove, grid_tiles, sample_cloud
from pipeline.stages.tiles import load_layout, map_tiles

log = logging.getLogger("ohrc.pipeline")

MIN_REFERENCE_VALID = 0.2
"""Least share of the reference cells within the search area that must hold a height."""
PARAMETERS = (
    Parameter(
        "align_search_m",
        "number",
        SEARCH_M,
        "radius of the coarse horizontal search for the DEM's offset from the reference DTM",
        unit="m",
        above=0,
        maximum=50000,
    ),
    Parameter(
        "align_repass",
        "boolean",
        False,
        "after alignment, move both cameras, triangulate again and grid with a wider search radius",
    ),
    Parameter(
        "repass_search_radius_m",
        "number",
        None,
        "search radius of the re-pass gridding",
        unit="m",
        above=0,
        maximum=1000,
        derived="2 x the grid stage's search radius",
    ),
)


def reference_around(path: Path | str, like: Grid, search_m: float) -> Elevation:
    """The reference DTM resampled (bilinear, at its own posting) onto a grid in the CRS of
    ``like`` over ``like``'s extent grown by ``search_m`` and clipped to the DTM.

    Raises DtmError for a DTM that is not lunar (pipeline.formats.dtm), and OhrcError when it does
    not reach the search area or holds heights in fewer than ``MIN_REFERENCE_VALID`` of its
    cells there."""
    path = Path(path)
    info = read_dtm_info(path)
    west, south, east, north = rasterio.transform.array_bounds(*like.shape, like.transform)
    area = (west - search_m, south - search_m, east + search_m, north + search_m)
    with rasterio.open(path) as src:
        window = from_bounds(*transform_bounds(like.crs, src.crs, *area), src.transform)
        col0, row0 = max(int(window.col_off), 0), max(int(window.row_off), 0)
        col1 = min(int(np.ceil(window.col_off + window.width)), src.width)
        row1 = min(int(np.ceil(window.row_off + window.height)), src.height)
        if col1 <= col0 or row1 <= row0:
            raise OhrcError(_not_reached(path, like, search_m, info))
        data = src.read(1, window=((row0, row1), (col0, col1)), masked=True)
        extent = transform_bounds(
            src.crs, like.crs, *rasterio.windows.bounds(((row0, row1), (col0, col1)), src.transform)
        )
    valid = float((~np.ma.getmaskarray(data) & np.isfinite(data.filled(np.nan))).mean())
    if valid < MIN_REFERENCE_VALID:
        raise OhrcError(
            f"the reference DTM {path} holds heights in only {valid:.0%} of its "
            f"cells within {search_m:.0f} m of the DEM (at least "
            f"{MIN_REFERENCE_VALID:.0%} needed): choose a NAC DTM with fewer voids "
            "over this site"
        )
    clipped = (
        max(area[0], extent[0]),
        max(area[1], extent[1]),
        min(area[2], extent[2]),
        min(area[3], extent[3]),
    )
    grid = lattice_grid(like, clipped, float(min(info.resolution)))
    return Elevation(resample_onto(path, grid), grid)


def _not_reached(path: Path, like: Grid, search_m: float, info) -> str:
    rows, cols = like.shape
    x, y = like.transform @ (cols / 2, rows / 2)
    lon, lat = Transformer.from_crs(like.crs, MOON_LONLAT, always_xy=True).transform(x, y)
    box = info.lonlat
    return (
        f"the reference DTM {path} does not reach within {search_m:.0f} m of the DEM "
        f"(DEM centre lon {lon % 360:.4f}, lat {lat:.4f}; the DTM covers lon "
        f"{box.lon_min:.4f} to {box.lon_max:.4f}, lat {box.lat_min:.4f} to "
        f"{box.lat_max:.4f}): give the NAC DTM of this site, or a larger align_search_m"
    )


def default_pipeline(search_m: float = SEARCH_M) -> CoregPipeline:
    """The stage's coregistration: coarse horizontal search, vertical shift, ICP."""
    return CoarseShift(search_m) + VerticalShift() + ICP()


def residuals(dem_path: Path, reference_path: Path | str) -> dict[str, float | None]:
    """DEM minus reference over the DEM's cells (reference resampled bilinearly onto the
    DEM's grid, or onto its average over at most ``FIT_CELLS`` cells): count, median, NMAD
    and RMSE (m)."""
    heights, grid = read_dem(dem_path, FIT_CELLS)
    stats = difference_stats(heights - resample_onto(reference_path, grid))
    return {
        key: stats[key] if np.isfinite(stats[key]) else None
        for key in ("count", "median", "nmad", "rmse")
    }


def regrid(context: StageContext, matrix: np.ndarray, crs: str) -> dict[str, Any]:
    """Move the tiles' triangulated clouds by ``matrix`` (map frame of ``crs``) and grid them
    with the grid stage's gridding (``grid_tiles``) at its posting and search radius, into
    ``context.out``; return the grid stage's figures of the moved cloud."""
    points = context.inputs["triangulate"]
    grid_figures = read_finished(context.inputs["grid"])["figures"]
    return grid_tiles(
        context,
        points,
        load_layout(points),
        grid_figures["posting_m"],
        grid_figures["search_radius_m"],
        MapMove(matrix, crs),
    )


def repass(context: StageContext, matrix: np.ndarray, crs: str) -> dict[str, Any]:
    """The re-pass of the module docstring into ``context.out``; its figures (``grid``: the
    grid stage's figures of the new cloud)."""
    inputs, spec = context.inputs, context.spec
    missing = sorted({"stereo", "crop", "bundle"} - set(inputs))
    if missing:
        raise OhrcError(
            f"align_repass re-triangulates the stereo disparities: the chain has "
            f"no finished {', '.join(missing)} stage; run it, or drop align_repass"
        )
    tiles = load_layout(inputs["triangulate"])
    sample = sample_cloud(inputs["triangulate"], tiles)
    moved = MapMove(matrix, crs).apply(sample)
    rotation, translation = kabsch(sample, moved)
    misfit = np.linalg.norm(sample @ rotation.T + translation - moved, axis=1)
    write_json(
        {
            "rotation": rotation.tolist(),
            "translation_m": translation.tolist(),
            "frame": "body-fixed (IAU Moon), x' = R x + t, metres",
            "fit_misfit_max_m": float(misfit.max()),
        },
        context.out / "cameras.json",
    )
    points = replace(context, out=context.out / "points")
    points.out.mkdir(exist_ok=True)
    map_tiles(
        points,
        tiles,
        triangulate_tile,
        inputs["stereo"],
        inputs["crop"],
        inputs["bundle"],
        spec,
        (rotation, translation),
    )
    grid_figures = read_finished(inputs["grid"])["figures"]
    radius = spec["repass_search_radius_m"] or 2 * grid_figures["search_radius_m"]
    figures = grid_tiles(context, points.out, tiles, grid_figures["posting_m"], radius)
    # the same disparities in the same order: the samples hold the same points
    again = sample_cloud(points.out, tiles)
    return {
        "grid": figures,
        "search_radius_m": radius,
        "completeness_before": completeness(inputs["grid"] / "dem.tif"),
        "completeness_after": completeness(context.out / "dem.tif"),
        "camera_fit_misfit_max_m": float(misfit.max()),
        "cloud_difference_max_m": float(np.linalg.norm(again - moved, axis=1).max()),
    }


def completeness(dem_path: Path) -> float:
    """The share of a DEM's footprint (convex hull of its valid cells) holding a height."""
    heights, _ = read_dem(dem_path, FIT_CELLS)
    return 1.0 - footprint_void_fraction(np.isfinite(heights))


def run(context: StageContext) -> dict[str, Any]:
    """Stage align: fit the default pipeline of the grid DEM onto ``reference_dtm`` and
    regrid the moved point cloud; without a reference, or when the fit is rejected, the
    grid DEM passes through unchanged and the figures say why."""
    source = context.inputs["grid"]
    reference_path = context.spec.get("reference_dtm")
    if not reference_path:
        pass_through(source, context.out)
        return {"aligned": False, "skipped": "no reference_dtm in the job spec"}
    search_m = context.spec["align_search_m"]
    dem = Elevation.read(source / "dem.tif", FIT_CELLS)
    reference = reference_around(reference_path, dem.grid, search_m)
    before = residuals(source / "dem.tif", reference_path)
    pipeline = default_pipeline(search_m)
    record = {
        "frame": {
            "crs": dem.grid.crs,
            "axes": "x east, y north (map m), z height above the 1737.4 km sphere (m)",
        }
    }
    try:
        pipeline.fit(reference, dem)
    except AlignmentRejected as exc:
        log.warning("stage align: keeping the unaligned DEM: %s", exc)
        pass_through(source, context.out)
        write_json(
            {
                "aligned": False,
                "reason": str(exc),
                "matrix": np.eye(4).tolist(),
                **record,
                "steps": pipeline.figures,
            },
            context.out / "transform.json",
        )
        return {
            "aligned": False,
            "reason": str(exc),
            "steps": pipeline.figures,
            "residual_before": before,
        }
    context.report(0.5)
    matrix = pipeline.fitted()
    extra: dict[str, Any] = {}
    if context.spec["align_repass"]:
        extra["repass"] = repass(context, matrix, dem.grid.crs)
        grid_figures = extra["repass"]["grid"]
    else:
        grid_figures = regrid(context, matrix, dem.grid.crs)
    write_json(
        {"aligned": True, "matrix": matrix.tolist(), **record, "steps": pipeline.figures},
        context.out / "transform.json",
    )
    return {
        **summary(pipeline),
        "fit_posting_m": dem.grid.posting_m,
        "residual_before": before,
        "residual_after": residuals(context.out / "dem.tif", reference_path),
        "valid_fraction": grid_figures["valid_fraction"],
        "steps": pipeline.figures,
        **extra,
    }


def summary(pipeline: CoregPipeline) -> dict[str, Any]:
    """The headline figures of a fitted default pipeline: the coarse shift (m) and its
    confidence, the vertical shift, ICP fitness and RMSE, the total transform's
    translation (m) and rotation (deg)."""
    steps, matrix = pipeline.figures, pipeline.fitted()
    return {
        "aligned": True,
        "coarse_shift_m": [steps["coarse"]["shift_x_m"], steps["coarse"]["shift_y_m"]],
        "coarse_confidence": steps["coarse"]["confidence"],
        "vertical_shift_m": steps["vertical"]["shift_m"],
        "icp_fitness": steps["icp"]["fitness"],
        "icp_rmse_m": steps["icp"]["inlier_rmse_m"],
        "translation_m": [float(v) for v in matrix[:3, 3]],
        "horizontal_shift_m": float(np.hypot(*matrix[:2, 3])),
        "rotation_deg": rotation_deg(matrix),
    }
