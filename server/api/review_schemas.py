"""Schemas of the review's geolocation record, downloads, landing-site hazards
(``server.api.routers.dems``) and the heights under the maps' cursor (``server.review.
heights``); lengths in metres, angles in degrees."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class ResidualOut(BaseModel):
    """DEM - reference over the DEM's cells (m)."""

    count: float | None = None
    median: float | None = None
    nmad: float | None = None
    rmse: float | None = None


class GeolocationOut(BaseModel):
    """What the align stage moved the DEM by onto the reference (map frame: east, north,
    up): the supplied cameras' geolocation error, which the validation's residual
    horizontal offset does not show. ``aligned`` False: the DEM kept its place (reason)."""

    aligned: bool
    reason: str | None
    east_m: float | None
    north_m: float | None
    horizontal_m: float | None
    vertical_m: float | None
    rotation_deg: float | None
    confidence: float | None = Field(
        description="coarse search: next candidate's NMAD over the winner's (1 ambiguous)"
    )
    icp_rmse_m: float | None
    residual_before: ResidualOut | None
    residual_after: ResidualOut | None


class DownloadOut(BaseModel):
    """A file of the DEM to download (``layer`` dem, ortho or difference) and its name."""

    layer: str
    name: str
    url: str


class StatsOut(BaseModel):
    median: float | None
    p95: float | None
    max: float | None


class BaselineOut(BaseModel):
    """One lander baseline's planes: the window actually used (m, cells), slope (deg)
    and roughness (m, RMS residual of the plane)."""

    baseline_m: float
    window_m: float
    window_cells: int
    slope_deg: StatsOut
    roughness_m: StatsOut


class FractionsOut(BaseModel):
    """Shares of the cells with a height: safe, steep, rough (a cell may be both)."""

    safe: float | None
    steep: float | None
    rough: float | None


class EllipseOut(BaseModel):
    """Inside the landing ellipse: area (m²), cells, safe share of the cells with a
    height, share without a height."""

    area_m2: float
    cells: int
    safe_fraction: float | None
    no_data_fraction: float


class HazardClassOut(BaseModel):
    code: int
    name: str
    rgba: list[int]


class HazardsOut(BaseModel):
    """The hazard analysis of a DEM under the thresholds asked for; ``extent`` (min x,
    min y, max x, max y, map m) is where the overlay PNG lies."""

    baselines: list[BaselineOut]
    max_slope_deg: float
    max_roughness_m: float
    fractions: FractionsOut
    ellipse: EllipseOut | None
    extent: list[float]
    classes: list[HazardClassOut]
    overlay_url: str
    export_urls: dict[str, str]


class ValidationIn(BaseModel):
    """The catalogued reference DTM to validate against: its id (``3`` or ``dtm:3``)."""

    reference_dtm: int | str


class ValidationOut(BaseModel):
    """The queued validation job: its id, the stages it runs, the DEM it will produce."""

    job_id: str
    stages: str
    dem_id: str


class PointIn(BaseModel):
    """A point on the 1737.4 km lunar sphere: longitude east (degrees; 0..360, -360..720
    accepted) and planetocentric latitude (degrees)."""

    model_config = ConfigDict(extra="forbid")

    lon: float = Field(ge=-360, le=720, allow_inf_nan=False, description="degrees east")
    lat: float = Field(ge=-90, le=90, allow_inf_nan=False, description="degrees north")


class PixelIn(BaseModel):
    """A position on an image: x along samples, y along lines (full-image pixels, CSM:
    pixel edges at whole numbers, the first pixel's centre at 0.5, 0.5)."""

    model_config = ConfigDict(extra="forbid")

    x: float = Field(ge=0, allow_inf_nan=False, description="sample")
    y: float = Field(ge=0, allow_inf_nan=False, description="line")


class PointHeightOut(BaseModel):
    """A ground point (longitude 0..360 east, planetocentric latitude, degrees) and the
    height there (m above the 1737.4 km sphere) of the raster named by ``source`` (its
    file or label) and ``source_id`` (its DEM id); all three null without a covering
    raster."""

    lon: float
    lat: float
    height_m: float | None
    source: str | None
    source_id: str | None


class GroundGridOut(BaseModel):
    """Where a lattice of the image's positions lies on the ground, through its camera:
    ``lonlat[row][column]`` is [lon, lat] degrees of image fraction (column / (size - 1)
    along the samples, row / (size - 1) down the lines), the first and last row and
    column on the image's outer pixel edges; longitudes continuous from the first point
    (past 360 or below 0 across the seam); every point on the sphere of 1737.4 km +
    ``height_m``, the height of ``source`` (a reference DTM) under the image centre, 0
    without one. ``footprint_offset_m``: the mean distance (m) from the lattice's corners
    to the catalogued footprint's (the label's corners), null without a footprint: how far
    the camera places the image from where its label says it lies."""

    size: int
    height_m: float
    source: str | None
    lonlat: list[list[list[float]]]
    footprint_offset_m: float | None
