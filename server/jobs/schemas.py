"""Pydantic schemas of the job API (separate from the ``Job`` database model).

Windows are <x, y, width, height> in full-image pixels (x counts samples, y lines, from 0);
times are UTC; progress fractions run from 0 to 1.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictInt, StrictStr, field_validator

from pipeline.stages.stereo import ALIGNMENT, SUBPIXEL_STEP
from server.core.limits import MAX_MOSAIC_DEMS, MAX_PARAMETERS
from server.core.models import JobKind, JobState
from server.jobs.estimate import MATCHER_MPX_S, MATCHING_PASSES, SUBPIXEL_PASSES
from server.review.dems import MAX_DEM_ID, MOSAIC_STEM

Window = Annotated[
    list[StrictInt], Field(min_length=4, max_length=4, description="x, y, width, height (pixels)")
]
ProductId = Annotated[StrictStr, Field(min_length=1, max_length=255)]
"""A product id (a PDS4 file stem), as given: no number stands for it."""
PathText = Annotated[StrictStr, Field(min_length=1, max_length=8192)]
"""A path as given (``server.paths`` refuses one past 4096 bytes, saying so)."""
DemId = Annotated[StrictStr, Field(min_length=1, max_length=MAX_DEM_ID)]
StageRange = Annotated[StrictStr, Field(max_length=200)]
"""FIRST..LAST or one stage name (an empty or blank text is not "every stage")."""
StageState = Literal["done", "running", "failed", "pending", "not selected"]


class JobRequest(BaseModel):
    """A job: the pair (two catalogued products, or a catalogued pair), crop windows,
    pipeline parameters, an optional reference DTM and the stages to run."""

    model_config = ConfigDict(extra="forbid")

    left: ProductId | None = Field(None, description="product id of the left image")
    right: ProductId | None = Field(None, description="product id of the right image")
    pair_id: StrictInt | None = Field(
        None, description="a catalogued pair (instead of left, right)"
    )
    left_window: Window
    right_window: Window | None = Field(None, description="proposed by the pipeline if absent")
    parameters: dict[str, Any] = Field(
        default_factory=dict,
        max_length=MAX_PARAMETERS,
        description="pipeline parameters (see the pipeline)",
    )
    reference_dtm: StrictInt | PathText | None = Field(
        None, description="id or path of a catalogued reference DTM"
    )
    stages: StageRange | None = Field(None, description="FIRST..LAST, one stage, or all if absent")

    @field_validator("stages")
    @classmethod
    def _some_stages(cls, stages: str | None) -> str | None:
        if stages is not None and not stages.strip():
            raise ValueError(
                "stages is empty: give FIRST..LAST or one stage name, or leave "
                "it out to run every stage"
            )
        return stages


class MosaicRequest(BaseModel):
    """A mosaic job: DEMs the app lists (GET /api/dems), highest priority first, blended
    over an optional NAC DTM beneath them all (``pipeline.pipelines.mosaic``)."""

    model_config = ConfigDict(extra="forbid")

    name: str = Field(
        min_length=1,
        max_length=100,
        description="the mosaic's name: letters, digits, _ . - (a file stem)",
    )
    dems: list[DemId] = Field(
        min_length=1, max_length=MAX_MOSAIC_DEMS, description="DEM ids, highest priority first"
    )
    reference_dtm: StrictInt | DemId | None = Field(
        None, description="a reference DTM id (dtm:<id>, or the bare number) beneath the DEMs"
    )
    blend_px: StrictInt | None = Field(
        None,
        gt=0,
        description="blending length (cells); pipeline.stages.mosaic.BLEND_PX, 14, if absent",
    )
    posting_m: float | None = Field(
        None, gt=0, allow_inf_nan=False, description="mosaic posting (m); the first DEM's if absent"
    )

    @field_validator("name")
    @classmethod
    def _file_stem(cls, name: str) -> str:
        if not MOSAIC_STEM.match(name):
            raise ValueError(
                f"{name!r} is not a file stem: use letters, digits, _ . and - "
                "(not first: . or -), without spaces or slashes"
            )
        return name


class JobOut(BaseModel):
    """A job's state and progress; a mosaic job has a name and no products."""

    model_config = ConfigDict(from_attributes=True)

    id: str
    kind: JobKind
    name: str | None
    state: JobState
    left_id: str | None
    right_id: str | None
    pair_id: int | None
    selection: str | None
    stage: str | None = Field(description="the stage running, or the last one that ran")
    progress: float = Field(description="fraction of the selected stages done")
    stage_progress: dict[str, float]
    attempts: int
    worker_id: str | None
    heartbeat_at: datetime | None
    cancel_requested: bool
    error_stage: str | None
    error_message: str | None
    dask_dashboard: str | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None


class StageOut(BaseModel):
    """One stage of a job: its state, progress, timing and the figures of its done.json."""

    name: str
    folder: str
    state: StageState
    fraction: float
    seconds: float | None = Field(description="run time of the finished stage, or so far")
    finished: str | None
    parameters: dict[str, Any] | None
    figures: dict[str, Any] | None


class JobDetail(JobOut):
    """A job with its spec and its stages."""

    spec: dict[str, Any]
    stages: list[StageOut]


class JobPage(BaseModel):
    """One page of jobs (newest first) and the number of jobs matching the filters."""

    total: int
    limit: int
    offset: int
    items: list[JobOut]


class ArtifactOut(BaseModel):
    """A file of the job folder, relative to it, and where to download it."""

    path: str
    size: int
    modified: datetime
    url: str


class TileOut(BaseModel):
    """One tile of a tiled stage: its id, core window <x, y, width, height> (left chip
    pixels) and state (done, running: started on a worker, pending: queued, failed)."""

    id: str
    window: list[int]
    state: Literal["done", "running", "pending", "failed"]


class TiledStageOut(BaseModel):
    """A tiled stage (stereo, triangulate, grid) that has started, its state and tiles."""

    stage: str
    state: Literal["done", "running", "failed"]
    tiles: list[TileOut]


class EstimateIn(BaseModel):
    """A job to estimate: its windows and the parameters that change its cost; ``pair_id``
    (optional) checks the windows against the pair's images and takes its GSD."""

    model_config = ConfigDict(extra="forbid")

    left_window: Window
    right_window: Window | None = None
    posting_m: float | None = Field(
        None, ge=0.01, le=1000, allow_inf_nan=False, description="DEM posting, metres"
    )
    matcher: Literal[tuple(MATCHER_MPX_S)] = "ncc"  # type: ignore[valid-type]
    alignment: Literal[tuple(MATCHING_PASSES)] = ALIGNMENT  # type: ignore[valid-type]
    subpixel: Literal[tuple(SUBPIXEL_PASSES)] = SUBPIXEL_STEP  # type: ignore[valid-type]
    tile_px: int = Field(2048, ge=64, le=8192, description="tile side, pixels")
    pair_id: StrictInt | None = None


class EstimateOut(BaseModel):
    """Expected processing time on this machine and output size (``server.jobs.estimate``)."""

    seconds: float
    output_bytes: int
    dem_size: list[int] = Field(description="DEM columns, rows")
    points: int = Field(description="point cloud size")
    peak_memory_bytes: int = Field(
        description="peak resident memory of the job's largest process (job or Dask worker)"
    )
    tiles: int = Field(description="tiles of the tiled stages (stereo, triangulate, grid)")
