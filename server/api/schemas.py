"""Pydantic schemas of the REST API (separate from the database models).

Angles in degrees, longitudes 0..360 east, lengths in metres, times UTC.
"""

from __future__ import annotations

import json
from dataclasses import fields
from dataclasses import fields as dataclass_fields
from datetime import datetime
from typing import TYPE_CHECKING, Annotated, Any, Literal, get_type_hints

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictInt,
    StrictStr,
    computed_field,
    create_model,
    field_validator,
)

from pipeline.formats.label import ProductLabel
from pipeline.pairs import PairCriteria, PairFigures
from server.api.review_schemas import DownloadOut, GeolocationOut
from server.catalog.checks import camera_advice
from server.core.limits import MAX_INGEST_PATHS
from server.core.models import CAMERA_SOURCES
from server.jobs.schemas import Window


class CameraOut(BaseModel):
    """A product's camera (``server.core.models.Camera``): where it came from, its CSM ISD (none
    for source ``label``), its status ("ok", "invalid: <reason>", or why there is none),
    how it was built, and its geolocation check against the download's lattice."""

    model_config = ConfigDict(from_attributes=True)

    source: Literal[CAMERA_SOURCES] = Field(  # type: ignore[valid-type]
        description="isd (beside the label), spice or oat (built at ingest), label (none: "
        "label geometry only)"
    )
    isd_path: str | None
    model_name: str | None
    sensor_name: str | None
    sha256: str | None
    status: str
    report: dict[str, Any] | None = Field(
        description="built cameras: line time chosen and both values (s), kernels or OAT "
        "convention and misfit (m); what was tried (inputs)"
    )
    geolocation_median_m: float | None = Field(
        description="median ground offset from the download's lattice, metres"
    )
    geolocation_max_m: float | None = Field(description="largest ground offset, metres")
    geolocation_points: int | None = Field(description="lattice points compared")


_NOT_LABEL_FIELDS = frozenset({"product_id", "label_path", "corners", "missing"})
"""ProductLabel fields the product answer gives otherwise (id, a path string, the footprint
polygon, a list) or not at all."""


def _label_fields() -> dict[str, Any]:
    """The ``ProductLabel`` fields a products row stores as they are (one declaration of the
    label's fields: ``pipeline.formats.label``)."""
    hints = get_type_hints(ProductLabel)
    return {
        f.name: (hints[f.name], ...)
        for f in dataclass_fields(ProductLabel)
        if f.name not in _NOT_LABEL_FIELDS
    }


if TYPE_CHECKING:  # the model made below, as type checkers can follow it

    class ProductLabelFields(BaseModel):
        """The label's fields."""
else:
    ProductLabelFields = create_model(
        "ProductLabelFields",
        __doc__="The fields of pipeline.formats.label.ProductLabel a "
        "product row stores (SI units, angles in degrees).",
        **_label_fields(),
    )


class ProductOut(ProductLabelFields):
    """One catalogued OHRC product (every label field, footprint, file and camera state)."""

    model_config = ConfigDict(from_attributes=True)

    id: str
    label_path: str
    footprint: dict[str, Any] | None = Field(
        validation_alias="footprint_geojson",
        description="GeoJSON Polygon (lon, lat); longitudes continuous across 0/360",
    )
    corners_source: str | None
    lon_min: float | None = Field(description="western edge; > lon_max when across 0/360")
    lon_max: float | None
    lat_min: float | None
    lat_max: float | None
    projection: str | None
    area: str | None
    job_id: str | None
    missing: list[str]
    image_status: str
    image_path: str | None
    ancillary: dict[str, str] | None = Field(
        description="the download's files of the product by kind: oat, oath, grid (the "
        "longitude/latitude lattice), browse"
    )
    camera: CameraOut | None

    @computed_field  # type: ignore[prop-decorator]
    @property
    def camera_advice(self) -> str | None:
        """How to give the product a usable camera; None when it has one."""
        if self.camera is not None and self.camera.status == "ok":
            return None
        return camera_advice(self.label_path)

    @field_validator("footprint", mode="before")
    @classmethod
    def _parse_geojson(cls, value: Any) -> Any:
        return json.loads(value) if isinstance(value, str) else value


class ProductPage(BaseModel):
    """One page of products and the number of products matching the filters."""

    total: int
    limit: int
    offset: int
    items: list[ProductOut]


class ReferenceDtmOut(BaseModel):
    """A reference DTM: bounds in CRS metres, resolution in metres, lon/lat box in degrees."""

    model_config = ConfigDict(from_attributes=True)

    id: int
    path: str
    crs_wkt: str
    left: float
    bottom: float
    right: float
    top: float
    resolution_x: float
    resolution_y: float
    width: int
    height: int
    nodata_fraction: float
    lon_min: float | None
    lon_max: float | None
    lat_min: float | None
    lat_max: float | None


class IngestRequest(BaseModel):
    """Files or folders to ingest, each inside an archive root or the data directory: at
    most MAX_INGEST_PATHS of them (``ohrc ingest`` takes any number)."""

    paths: list[Annotated[StrictStr, Field(max_length=8192)]] = Field(
        min_length=1, max_length=MAX_INGEST_PATHS
    )


class IngestLineOut(BaseModel):
    """The outcome for one file."""

    model_config = ConfigDict(from_attributes=True)

    path: str
    kind: str
    status: str
    product_id: str | None
    message: str


class IngestReportOut(BaseModel):
    """All report lines of an ingestion and the number of lines per status."""

    model_config = ConfigDict(from_attributes=True)

    lines: list[IngestLineOut]
    counts: dict[str, int]


class HealthOut(BaseModel):
    """Liveness and catalog size."""

    status: str
    version: str
    products: int
    database: Literal["ok", "slow", "unavailable", "unknown"] = Field(
        description="the catalog database answered (ok), answered late (slow: products is "
        "the last count), or failed (unavailable)"
    )


class ScoreTermOut(BaseModel):
    """One named part of a pair's score: value 0..1, weight, contribution, reason."""

    name: str
    value: float
    weight: float
    contribution: float
    reason: str


class PairBase(BaseModel):
    """Catalog state of a pair: its id and verdict under the criteria in force."""

    model_config = ConfigDict(from_attributes=True)

    id: int
    score: float = Field(description="0..1, the sum of the terms' contributions")
    candidate: bool = Field(description="passes every hard criterion")
    recommended: bool = Field(description="a candidate with B/H in the recommended range")
    flags: list[str] = Field(description="risks, one sentence each")
    rejections: list[str] = Field(description="the hard criteria it fails")


def _pair_figure_fields() -> dict[str, Any]:
    """The ``PairFigures`` fields, as a pair row returns them."""
    return {name: (hint, ...) for name, hint in get_type_hints(PairFigures).items()}


if TYPE_CHECKING:  # what the model made below holds, as type checkers can follow it

    class PairOut(PairBase, PairFigures):
        """One stereo pair."""
else:
    PairOut = create_model(
        "PairOut",
        __base__=PairBase,
        __doc__="One stereo pair: every figure of "
        "pipeline.pairs.PairFigures (degrees, metres, hours) and its verdict.",
        **_pair_figure_fields(),
    )


class PairDetailOut(PairOut):
    """One pair with the explanation of its score and its common footprint."""

    terms: list[ScoreTermOut]
    common_footprint: dict[str, Any] | None = Field(
        description="GeoJSON Polygon (lon, lat); longitudes continuous across 0/360"
    )


class PairPage(BaseModel):
    """One page of pairs and the number of pairs matching the filters."""

    total: int
    limit: int
    offset: int
    items: list[PairOut]


class PairCountsOut(BaseModel):
    """Pairs in the table, candidates among them, recommended candidates."""

    model_config = ConfigDict(from_attributes=True)

    pairs: int
    candidates: int
    recommended: int


class PairCriteriaOut(BaseModel):
    """The pair criteria in force and the resulting counts."""

    criteria: dict[str, float]
    counts: PairCountsOut


if TYPE_CHECKING:  # a model of optional floats, one per PairCriteria field
    PairCriteriaIn = BaseModel
else:
    PairCriteriaIn = create_model(
        "PairCriteriaIn",
        __config__=ConfigDict(extra="forbid"),
        __doc__="Criteria to change (the others keep their values): fractions, degrees, days.",
        **{
            f.name: (float | None, Field(None, ge=0, allow_inf_nan=False))
            for f in fields(PairCriteria)
        },
    )


class StretchOut(BaseModel):
    """A linear contrast stretch of 8-bit DN: ``low`` shows black, ``high`` white."""

    low: float
    high: float


class TileInfoOut(BaseModel):
    """How to address a product's image tiles (``server.catalog.tiling``): zoom z shows
    ``resolutions[z]`` = 2**(max_zoom - z) image pixels per tile pixel; tile (x, y) covers
    image columns [x * tile_size * r, (x + 1) * tile_size * r) and as many rows from the top."""

    width: int = Field(description="image samples (columns)")
    height: int = Field(description="image lines (rows)")
    tile_size: int = Field(description="tile side, pixels")
    max_zoom: int = Field(description="the zoom showing image pixels one to one")
    resolutions: list[int] = Field(description="image pixels per tile pixel, zoom 0 first")
    url: str = Field(description="PNG tile address, with {z}, {x}, {y} to fill in")
    stretch: StretchOut = Field(description="default stretch: 2nd and 98th percentile DN")


class ProposeWindowIn(BaseModel):
    """A crop window drawn on the pair's left image."""

    model_config = ConfigDict(extra="forbid")

    left_window: Window


class ProposeWindowOut(BaseModel):
    """The right window seeing the left window's ground (full-image pixels of the right
    image), the cameras' projection it started from and the coarse matching score."""

    right_window: list[int]
    projected_window: list[int]
    score: float | None = Field(description="normalised correlation of the coarse match")
    method: Literal["cameras+coarse-match", "cameras"] = Field(
        description="moved by the coarse match, or the camera projection kept"
    )
    warning: str | None = Field(None, description="why to check it by eye (a weak or no match)")


class OverlapOut(BaseModel):
    """The pair's common ground footprint as polygons [[x, y], ...] in each image's pixel
    coordinates (x = sample, y = line, CSM: the first pixel's centre at (0.5, 0.5)), and the
    left window <x, y, width, height> (full-image pixels) that covers it: the "whole overlap"
    job window (null when the footprints do not meet)."""

    left: list[list[float]]
    right: list[list[float]]
    whole_window: list[int] | None = Field(
        description="left window covering the common footprint, full-image pixels"
    )


class RoiIn(BaseModel):
    """A crop window pair to save under a name."""

    model_config = ConfigDict(extra="forbid")

    name: str = Field(min_length=1, max_length=200)
    left_window: Window
    right_window: Window | None = None


class RoiOut(BaseModel):
    """A saved region of interest of a pair: windows <x, y, width, height>, pixels."""

    model_config = ConfigDict(from_attributes=True)

    id: int
    pair_id: int
    name: str
    left_window: list[int]
    right_window: list[int] | None
    created_at: datetime


# --- DEM review (server.review, server.api.routers.dems) -----------------------------------

Finite = Annotated[float, Field(allow_inf_nan=False)]
Vertex = tuple[Finite, Finite]
"""A polyline vertex in map metres: [x, y]."""
LonLat = tuple[
    Annotated[float, Field(ge=-360, le=720, allow_inf_nan=False)],
    Annotated[float, Field(ge=-90, le=90, allow_inf_nan=False)],
]
"""A polyline vertex in degrees: [lon, lat], longitude east (0..360; -360..720 accepted,
for lines drawn across the seam), latitude -90..90."""
Reference = StrictInt | Annotated[StrictStr, Field(min_length=1, max_length=300)]
"""A DEM id or a reference DTM id (its number)."""


MAX_PROFILE_VERTICES = 10_000


class DemOut(BaseModel):
    """A DEM the application knows (never a file path): ``id`` is ``job:<job id>:<stage>``,
    ``mosaic:<name>`` or ``dtm:<id>``; size in cells, posting in metres; ``reference`` is
    the id of the reference DTM it is compared with by default."""

    id: str
    kind: Literal["job", "mosaic", "dtm"]
    label: str
    job_id: str | None
    stage: str | None
    width: int
    height: int
    posting_m: float
    reference: str | None
    modified: datetime


class BoundsOut(BaseModel):
    """A DEM's edges in its map CRS, metres."""

    left: float
    bottom: float
    right: float
    top: float


class LonLatBoxOut(BaseModel):
    """A lon/lat box in degrees (0..360 east; ``lon_min > lon_max`` across 0/360)."""

    lon_min: float
    lon_max: float
    lat_min: float
    lat_max: float


class DemDetailOut(DemOut):
    """A DEM's map CRS (WKT, PROJ), bounds, lon/lat box, height range (m above the 1737.4 km
    sphere), no-data share, reference, the job's validation figures and align shift, if
    any, whether an ortho textures its 3D view, its saved profiles and downloads."""

    crs_wkt: str
    crs_proj: str
    bounds: BoundsOut
    lonlat: LonLatBoxOut
    height_min_m: float | None
    height_max_m: float | None
    nodata_fraction: float
    reference_label: str | None
    validation: dict[str, Any] | None
    has_ortho: bool
    profiles: int
    geolocation: GeolocationOut | None = None
    downloads: list[DownloadOut] = []


class DemTilesOut(BaseModel):
    """How to address a DEM's map tiles, in the DEM's own map CRS: zoom z shows
    ``resolutions[z]`` metres per pixel (posting * 2**(max_zoom - z)); tile (x, y) of zoom
    z spans 256 pixels from ``origin`` (the top-left corner) rightwards and downwards."""

    crs: str = Field(description="PROJ string of the DEM's map CRS")
    crs_wkt: str
    extent: list[float] = Field(description="min x, min y, max x, max y (m)")
    origin: list[float] = Field(description="x, y of the top-left corner (m)")
    tile_size: int
    max_zoom: int
    resolutions: list[float] = Field(description="metres per pixel at zoom 0 .. max_zoom")
    url: str = Field(description="template with {z}, {x}, {y}; add ?style=...&layer=...")
    styles: list[str]
    layers: list[str]


class LegendStopOut(BaseModel):
    """A colour stop of a scale: value (in the legend's units) and colour (#rrggbb)."""

    value: float
    color: str


class LegendOut(BaseModel):
    """A style's colour scale: limits and stops in ``units`` (m, deg, none for shades)."""

    style: str
    units: str
    min: float
    max: float
    stops: list[LegendStopOut]


class ProfileIn(BaseModel):
    """A profile to sample: exactly one of ``line`` (the DEM's map metres) or ``lonlat``
    (degrees, 0..360 east); ``spacing_m`` defaults to the DEM posting; ``reference`` is a
    DEM id or reference DTM id (default: the DEM's reference)."""

    model_config = ConfigDict(extra="forbid")

    line: list[Vertex] | None = Field(None, max_length=MAX_PROFILE_VERTICES)
    lonlat: list[LonLat] | None = Field(None, max_length=MAX_PROFILE_VERTICES)
    spacing_m: float | None = Field(None, gt=0, allow_inf_nan=False)
    reference: Reference | None = None


class ProfileSampleOut(BaseModel):
    """One sample: distance along the line and map position (m), lon (0..360 E) and lat
    (deg), DEM, reference and DEM - reference heights (m; null at a gap)."""

    distance_m: float
    x: float
    y: float
    lon: float
    lat: float
    dem_m: float | None
    reference_m: float | None
    difference_m: float | None


class ProfileFiguresOut(BaseModel):
    """The difference along the profile (``pipeline.geometry.stats``; null without a value) and
    the line's length (m)."""

    length_m: float
    count: int
    rmse: float | None
    bias: float | None
    nmad: float | None
    std: float | None
    median: float | None
    le90: float | None
    min: float | None
    max: float | None


class ProfileOut(BaseModel):
    """A sampled profile, the spacing used and the reference it was compared with."""

    samples: list[ProfileSampleOut]
    figures: ProfileFiguresOut
    spacing_m: float
    reference: str | None
    reference_name: str | None = Field(None, description="the reference's file name")


class SavedProfileIn(BaseModel):
    """A profile to save with the DEM: a name and exactly one of ``line`` (map metres) or
    ``lonlat`` (degrees, 0..360 east)."""

    model_config = ConfigDict(extra="forbid")

    name: str = Field(min_length=1, max_length=200)
    line: list[Vertex] | None = Field(None, max_length=MAX_PROFILE_VERTICES)
    lonlat: list[LonLat] | None = Field(None, max_length=MAX_PROFILE_VERTICES)


class SavedProfileOut(BaseModel):
    """A saved profile: its vertices in lon/lat (as stored) and in this DEM's map metres."""

    id: str
    name: str
    dem: str
    created: str
    lonlat: list[list[float]]
    line: list[list[float]]


class View3dIn(BaseModel):
    """What the 3D view should show: at most ``triangle_budget`` triangles, heights
    multiplied by ``exaggeration``, the terrain textured with its hillshade or the job's
    ortho image; ``reference`` as for profiles."""

    model_config = ConfigDict(extra="forbid")

    triangle_budget: int = Field(500_000, ge=2, le=4_000_000)
    exaggeration: float = Field(1.0, ge=0.1, le=20.0)
    texture: Literal["hillshade", "ortho"] = "hillshade"
    reference: Reference | None = None


class View3dOut(BaseModel):
    """The loaded 3D scene: the viser client's address, the terrain mesh's vertex and
    face counts, the texture's width and height (pixels), and what else it holds."""

    url: str
    vertices: int
    faces: int
    texture_size: list[int]
    reference: bool
    profiles: int
    cameras: int
    notes: list[str]
