"""The mosaic pipeline: finished DEMs (highest priority first) blended over an optional NAC
DTM by ``pipeline.stages.mosaic``; the job queue runs it like the stereo pipeline (progress,
log, cancellation, retry, artifacts: ``server.jobs.pipelines``).

A mosaic job's spec (its ``job.json``): ``kind`` "mosaic"; ``name`` (a file stem);
``dems``, the DEM files, highest priority first, and ``dem_ids``, the ids they were named
by; ``reference_dtm``, the NAC DTM beneath every DEM (or None), and ``reference_id``;
``blend_px``, the blending length in cells (default 14); ``posting_m``, the mosaic's
posting in metres (None: the first DEM's). The grid is the first DEM's (its map CRS and
cell lattice) over the union of the DEMs' bounds: DEMs in another map projection are
reprojected onto it; a DEM of another body is refused with the reason (at submission by
the server, at run time by ``pipeline.stages.mosaic``).

The job's one stage, ``mosaic``, writes the folder of the stereo chain's mosaic stage
(``90-mosaic/``: ``dem.tif``, ``dem_source.tif``, ``dem_weight.tif``, ``done.json`` with
the figures), so its result is the DEM ``job:<job id>:mosaic`` that the review lists and
opens like any job DEM.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from rasterio.errors import RasterioError

from pipeline.errors import OhrcError
from pipeline.fileio import existing_file
from pipeline.formats.raster import Grid
from pipeline.parameters import Parameter, ParameterError, resolve
from pipeline.stage import Progress, Stage, StageContext, run_stages
from pipeline.stages.mosaic import PARAMETERS as BLEND_PARAMETERS
from pipeline.stages.mosaic import mosaic, mosaic_grid, window_cells

KIND = "mosaic"
SPEC_FIELDS = (
    "kind",
    "name",
    "dems",
    "dem_ids",
    "reference_dtm",
    "reference_id",
    "blend_px",
    "posting_m",
)
BYTES_PER_CELL = 9
"""Disk per mosaic cell: float32 heights, uint8 source index, float32 weight (bytes)."""
MEMORY_BYTES_PER_CELL_LAYER = 32
MEMORY_BYTES_PER_CELL = 64
"""The mosaic is built by bands (pipeline.stages.mosaic): about 32 bytes per cell of a
band's window and input (float64 heights, weight, share) plus 64 per cell (the composite
and its temporaries)."""
MEMORY_LIMIT_BYTES = 6_000_000_000
"""Memory a mosaic job may take (bytes): a quarter of the 24 GB machine."""
MAX_GRID_CELLS = 4_000_000_000
"""Cells a mosaic grid may have: 16 GB of float32 heights, three whole OHRC strips at their
0.25 m GSD. The mosaic is built by bands, so its memory alone would let a grid of any
height through, to fail later for want of disk."""


def blend_stage(context: StageContext) -> dict[str, Any]:
    """The mosaic stage: the spec's DEMs (priority count..1, first on top) over its NAC
    DTM into ``dem.tif``; the figures of ``pipeline.stages.mosaic.mosaic``."""
    spec = context.spec
    count = len(spec["dems"])
    inputs = [(Path(path), float(count - index)) for index, path in enumerate(spec["dems"])]
    context.check_cancelled()
    return mosaic(
        inputs,
        context.out / "dem.tif",
        spec["blend_px"],
        nac=spec.get("reference_dtm"),
        posting_m=spec.get("posting_m"),
    )


PARAMETERS = (
    *BLEND_PARAMETERS,
    Parameter(
        "posting_m",
        "number",
        None,
        "the mosaic's posting",
        unit="m",
        above=0,
        maximum=1000,
        advanced=False,
        derived="the first DEM's",
    ),
)
STAGES = (Stage("mosaic", "90-mosaic", ("dems", "reference_dtm"), blend_stage, PARAMETERS),)


def validate_mosaic_spec(spec: dict[str, Any]) -> dict[str, Any]:
    """A copy of the spec with the files made absolute and the parameters resolved; raise
    ParameterError naming the bad field."""
    unknown = sorted(set(spec) - set(SPEC_FIELDS))
    if unknown:
        raise ParameterError(unknown[0], f"unknown mosaic parameter(s): {', '.join(unknown)}")
    if spec.get("kind") != KIND:
        raise ParameterError(
            "kind", f"kind must be {KIND!r} for a mosaic job, got {spec.get('kind')!r}"
        )
    dems = spec.get("dems")
    if not isinstance(dems, list) or not dems or not all(isinstance(d, str) for d in dems):
        raise ParameterError("dems", "dems must list one DEM file or more, highest priority first")
    try:
        out = dict(spec, dems=[existing_file(path, "dems") for path in dems])
    except OhrcError as exc:
        raise ParameterError("dems", str(exc)) from None
    if len(set(out["dems"])) < len(dems):
        raise ParameterError("dems", "dems names a DEM file twice: give each DEM once")
    if out.get("reference_dtm") is not None:
        try:
            out["reference_dtm"] = existing_file(str(out["reference_dtm"]), "reference_dtm")
        except OhrcError as exc:
            raise ParameterError("reference_dtm", str(exc)) from None
        if out["reference_dtm"] in out["dems"]:
            raise ParameterError(
                "reference_dtm", "reference_dtm is also among dems: it lies beneath them already"
            )
    return resolve(PARAMETERS, out)


def grid_of(spec: dict[str, Any]) -> Grid:
    """The grid the mosaic of a validated spec will have (reads the DEMs' headers)."""
    return mosaic_grid([Path(path) for path in spec["dems"]], spec.get("posting_m"))


def check_memory(spec: dict[str, Any], grid: Grid) -> None:
    """Raise OhrcError when the grid has more than MAX_GRID_CELLS cells, or one band of the
    mosaic on it (its rows of the grid's whole width:
    ``pipeline.stages.mosaic.window_cells``) would take more memory than
    MEMORY_LIMIT_BYTES (the figures and what to change said)."""
    cells = grid.shape[0] * grid.shape[1]
    if cells > MAX_GRID_CELLS:
        raise OhrcError(
            f"the mosaic grid would be {grid.shape[1]} x {grid.shape[0]} cells at "
            f"{grid.posting_m:g} m, more than the {MAX_GRID_CELLS:,} cells a mosaic may have: "
            "give a coarser posting_m, or mosaic DEMs that lie closer together"
        )
    layers = len(spec["dems"]) + (spec.get("reference_dtm") is not None)
    cells = window_cells(grid, layers, spec["blend_px"])
    need = cells * (MEMORY_BYTES_PER_CELL_LAYER * layers + MEMORY_BYTES_PER_CELL)
    if need > MEMORY_LIMIT_BYTES:
        raise OhrcError(
            f"the mosaic grid would be {grid.shape[1]} x {grid.shape[0]} cells at "
            f"{grid.posting_m:g} m with {layers} inputs, bands of its width about "
            f"{need / 1e9:.1f} GB of memory, "
            f"more than the {MEMORY_LIMIT_BYTES / 1e9:.0f} GB a mosaic job may take: give a "
            "coarser posting_m, or mosaic DEMs that lie closer together"
        )


def estimated_bytes(spec: dict[str, Any]) -> int:
    """Disk the mosaic's rasters will need (bytes), from its grid's cells; 0 when a DEM can
    no longer be read (the job then fails saying which)."""
    try:
        grid = grid_of(spec)
    except (OSError, RasterioError):
        return 0
    return BYTES_PER_CELL * grid.shape[0] * grid.shape[1]


def run_mosaic(
    spec: dict[str, Any],
    job_dir: Path,
    *,
    selection: str | None = None,
    progress: Progress | None = None,
    cancelled: Callable[[], bool] | None = None,
    client: Any = None,
) -> dict[str, dict[str, Any]]:
    """Validate the spec and run the mosaic stage over ``job_dir`` (``client`` unused: the
    mosaic is built in this process)."""
    return run_stages(
        list(STAGES),
        validate_mosaic_spec(spec),
        Path(job_dir),
        selection=selection,
        progress=progress,
        cancelled=cancelled,
    )
