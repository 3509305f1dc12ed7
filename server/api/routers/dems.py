"""DEM review: the DEMs the app knows, their map tiles and legends, elevation profiles,
saved profiles, and the viser 3D view (``server.review``).

A DEM is named by its id (``job:<job id>:<stage>``, ``mosaic:<name>``, ``dtm:<id>``), never
by a path. Unknown ids answer 404; requests these rasters cannot answer (a line off the
DEM, a missing reference, a reference whose CRS is not lunar...) 422 with the reason.
"""

from __future__ import annotations

import tempfile
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Literal

import msgspec
import numpy as np
from fastapi import APIRouter, Depends, FastAPI, HTTPException, Query, Request, Response
from fastapi.responses import FileResponse

from pipeline.geometry.hazards import Ellipse
from pipeline.geometry.profile import Profile, lonlat_to_map
from pipeline.pipelines.geolocation import applied_shift
from server.api.deps import (
    DemDep,
    PipelineDep,
    SessionDep,
    SettingsDep,
    answers,
    wake_worker,
)
from server.api.http_cache import TILE_CACHE, cached
from server.api.review_schemas import HazardsOut, ValidationIn, ValidationOut
from server.api.schemas import (
    DemDetailOut,
    DemOut,
    DemTilesOut,
    LegendOut,
    ProfileIn,
    ProfileOut,
    SavedProfileIn,
    SavedProfileOut,
    View3dIn,
    View3dOut,
)
from server.catalog.browse import TILE_SIZE
from server.core.file_access import FileRefused, real_file
from server.core.models import Job
from server.core.settings import Settings
from server.review import hazards, saved
from server.review.dems import (
    DemRef,
    list_dems,
    resolve_reference,
    validation_figures,
)
from server.review.downloads import LAYERS as DOWNLOAD_LAYERS
from server.review.downloads import downloads
from server.review.maps import LAYERS, render_tile, style_legend, tile_request
from server.review.profiles import (
    check_line,
    line_vertices,
    profile_csv,
    sample_profile,
    sample_records,
)
from server.review.rasters import ReviewError, dem_info, grid_of, proj_string
from server.review.scene import ortho_path
from server.review.scene_load import build_scene
from server.review.styles import STYLES, Style
from server.review.tiles import TileMatrix
from server.review.validation_job import check_seedable, submit_validation, validation_spec
from server.review.view3d import Viewer, listen_host

StyleName = Literal[STYLES]  # type: ignore[valid-type]
DownloadLayer = Literal[DOWNLOAD_LAYERS]  # type: ignore[valid-type]
ExportLayer = Literal[hazards.EXPORT_LAYERS]  # type: ignore[valid-type]
LayerName = Literal[LAYERS]  # type: ignore[valid-type]
ReferenceQuery = Annotated[
    str | None,
    Query(
        description="a DEM id or reference DTM id to compare with (default: the DEM's reference)"
    ),
]
_viewer_lock = threading.Lock()


@asynccontextmanager
async def _stop_viewer(app: FastAPI) -> AsyncIterator[None]:
    yield
    viewer = getattr(app.state, "view3d", None)
    if viewer is not None:
        viewer.stop()


router = APIRouter(prefix="/dems", tags=["DEM review"], lifespan=_stop_viewer)


def reference_path(
    dem: DemRef,
    reference: str | int | None,
    session: SessionDep,
    settings: SettingsDep,
    pipeline: PipelineDep,
) -> tuple[Path | None, str | None]:
    """(path, id) of the raster to compare with: the one asked for, else the DEM's."""
    if reference is None:
        path, ref_id = dem.reference_path, dem.reference_id
    else:
        other = resolve_reference(session, settings.data_dir, pipeline.folders, reference)
        path, ref_id = other.path, other.id
    if path is not None:
        real_file(path, settings.allowed_roots, "reference DTM")
    return path, ref_id


def dem_out(dem: DemRef) -> dict:
    """The fields of DemOut."""
    grid = grid_of(dem.path)
    modified = datetime.fromtimestamp(dem.path.stat().st_mtime, UTC)
    return dict(
        id=dem.id,
        kind=dem.kind,
        label=dem.label,
        job_id=dem.job_id,
        stage=dem.stage,
        width=grid.shape[1],
        height=grid.shape[0],
        posting_m=grid.posting_m,
        reference=dem.reference_id,
        modified=modified,
    )


@router.get("", response_model=list[DemOut], summary="List every DEM the app knows")
def list_all(session: SessionDep, settings: SettingsDep, pipeline: PipelineDep) -> list[DemOut]:
    """Each job's finished stage DEMs (newest job first), the mosaics, the reference DTMs."""
    return [
        DemOut(**dem_out(dem))
        for dem in list_dems(session, settings.data_dir, pipeline.folders)
        if _readable(dem, settings)
    ]


@router.get("/{dem_id}", response_model=DemDetailOut, summary="One DEM's metadata")
def detail(
    dem: DemDep, session: SessionDep, settings: SettingsDep, pipeline: PipelineDep
) -> DemDetailOut:
    """CRS, bounds, posting, size, lon/lat box, height range, reference, the job's
    validation figures and the align stage's correction (``geolocation``), the files to
    download; 404 for an unknown id."""
    with answers():
        info = dem_info(dem.path)
    profiles = saved.load_profiles(saved.profiles_file(settings.data_dir, dem))["features"]
    left, bottom, right, top = info.bounds
    box = info.lonlat
    return DemDetailOut(
        **dem_out(dem),
        crs_wkt=info.grid.crs,
        crs_proj=info.crs_proj,
        bounds=dict(left=left, bottom=bottom, right=right, top=top),
        lonlat=dict(
            lon_min=box.lon_min, lon_max=box.lon_max, lat_min=box.lat_min, lat_max=box.lat_max
        ),
        height_min_m=_finite(info.height_min_m),
        height_max_m=_finite(info.height_max_m),
        nodata_fraction=info.nodata_fraction,
        reference_label=dem.reference_path.name if dem.reference_path else None,
        validation=validation_figures(dem),
        has_ortho=ortho_path(dem) is not None,
        profiles=len(profiles),
        geolocation=applied_shift(dem.job_dir) if dem.job_dir else None,
        downloads=[
            dict(layer=d.layer, name=d.name, url=f"/api/dems/{dem.id}/download/{d.layer}")
            for d in downloads(dem, _job(session, dem), pipeline.folders)
        ],
    )


@router.get(
    "/{dem_id}/download/{layer}",
    response_class=FileResponse,
    responses={200: {"content": {"image/tiff": {}}}},
    summary="Download the DEM, its ortho image or its difference map",
)
def download(
    dem: DemDep, layer: DownloadLayer, session: SessionDep, pipeline: PipelineDep
) -> FileResponse:
    """The GeoTIFF named ``<pair>_<window>_<layer>.tif`` (``server.review.downloads``);
    GDAL reads it in place with ``/vsicurl/`` (ranges supported). 404 when the DEM has no
    such file (no ortho, no validation)."""
    offered = {d.layer: d for d in downloads(dem, _job(session, dem), pipeline.folders)}
    if layer not in offered:
        raise HTTPException(404, f"{dem.id} has no {layer} file: it offers {sorted(offered)}")
    chosen = offered[layer]
    return FileResponse(chosen.path, media_type="image/tiff", filename=chosen.name)


@router.post(
    "/{dem_id}/validate",
    response_model=ValidationOut,
    status_code=201,
    summary="Validate a job's DEM later against a catalogued DTM",
)
def validate_later(
    dem: DemDep,
    body: ValidationIn,
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    pipeline: PipelineDep,
) -> ValidationOut:
    """Queue a validation job: the DEM's job again with ``reference_dtm`` set, running
    align..validate on that job's finished stages up to grid (``server.review.
    validation_job``). 422 for a DEM that is not a stereo job's, an unknown DTM or a job
    whose stages up to grid have not finished."""
    job = _job(session, dem)
    if job is None:
        raise HTTPException(422, f"{dem.id} is not a job's DEM: validate a stereo job's DEM")
    with answers():
        check_seedable(settings.data_dir, job, pipeline.folders)
        reference = resolve_reference(
            session, settings.data_dir, pipeline.folders, body.reference_dtm
        )
        if reference.kind != "dtm":
            raise ReviewError(f"{reference.id} is not a catalogued reference DTM: give a dtm id")
        real_file(reference.path, settings.allowed_roots, "reference DTM")
        spec = pipeline.validate(validation_spec(job, str(reference.path)))
        queued = submit_validation(session, settings.data_dir, job, spec, pipeline.folders)
    wake_worker(request)
    return ValidationOut(
        job_id=queued.id, stages=queued.selection or "", dem_id=f"job:{queued.id}:mosaic"
    )


def hazard_parameters(
    baseline_m: Annotated[
        list[float] | None, Query(description="lander baselines (m); default 2 and 5")
    ] = None,
    max_slope_deg: Annotated[float, Query(gt=0, lt=90)] = 15.0,
    max_roughness_m: Annotated[float, Query(gt=0)] = 0.3,
) -> hazards.HazardParameters:
    """The hazard thresholds and baselines of the query."""
    return hazards.HazardParameters(tuple(baseline_m or (2.0, 5.0)), max_slope_deg, max_roughness_m)


HazardDep = Annotated[hazards.HazardParameters, Depends(hazard_parameters)]


@router.get("/{dem_id}/hazards", response_model=HazardsOut, summary="Landing-site hazards")
def hazard_figures(
    dem: DemDep,
    request: Request,
    parameters: HazardDep,
    ellipse: Annotated[
        list[float] | None,
        Query(
            min_length=4,
            max_length=5,
            description="landing ellipse: x, y (map m), semi-major, semi-minor (m), "
            "azimuth of the major axis (deg clockwise from north, default 0)",
        ),
    ] = None,
) -> HazardsOut:
    """Slope (deg) and roughness (m) of least-squares planes over each lander baseline,
    the hazard map's class shares under the thresholds, the safe share of the landing
    ellipse; the overlay PNG's and the GeoTIFF exports' addresses. 422 for a baseline
    longer than the DEM, an ellipse off it, or a DEM too large."""
    with answers():
        result = hazards.analyse(dem.path, parameters)
        shape = Ellipse(*ellipse) if ellipse else None
        figures = hazards.figures(result, shape)
    query = request.url.query
    base = f"/api/dems/{dem.id}/hazards"
    exports = {"hazard": f"{base}.tif?{query}&layer=hazard"}
    for fit in result.fits:
        for layer in ("slope", "roughness"):
            exports[f"{layer}_{fit.baseline_m:g}m"] = (
                f"{base}.tif?{query}&layer={layer}&export_baseline_m={fit.baseline_m:g}"
            )
    return HazardsOut(**figures, overlay_url=f"{base}.png?{query}", export_urls=exports)


@router.get(
    "/{dem_id}/hazards.png",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}},
    summary="The hazard map as an overlay PNG",
)
def hazard_overlay(dem: DemDep, parameters: HazardDep) -> Response:
    """One pixel a DEM cell over the DEM's extent: safe green, slope orange, roughness
    red, both magenta, no height transparent."""
    with answers():
        png = hazards.overlay_png(hazards.analyse(dem.path, parameters))
    return Response(png, media_type="image/png")


@router.get(
    "/{dem_id}/hazards.tif",
    response_class=Response,
    responses={200: {"content": {"image/tiff": {}}}},
    summary="Export the hazard map, a slope or a roughness as GeoTIFF",
)
def hazard_export(
    dem: DemDep,
    parameters: HazardDep,
    layer: ExportLayer = "hazard",
    export_baseline_m: Annotated[float | None, Query(description="baseline (m)")] = None,
) -> Response:
    """A GeoTIFF on the DEM's grid: hazard codes (uint8: 0 safe, 1 slope, 2 roughness,
    3 both, 255 no height) or one baseline's slope (deg) or roughness (m)."""
    with answers(), tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "hazard.tif"
        hazards.export_geotiff(
            hazards.analyse(dem.path, parameters), layer, export_baseline_m, path
        )
        data = path.read_bytes()
    stem = dem.id.replace(":", "_")
    name = (
        f"{stem}_{layer}.tif" if layer == "hazard" else f"{stem}_{layer}_{export_baseline_m}m.tif"
    )
    return Response(
        data,
        media_type="image/tiff",
        headers={"Content-Disposition": f'attachment; filename="{name}"'},
    )


@router.get("/{dem_id}/tiles", response_model=DemTilesOut, summary="The DEM's tile matrix")
def tiles(dem: DemDep) -> DemTilesOut:
    """The tile matrix in the DEM's own map CRS and the tile URL template."""
    matrix = TileMatrix(grid_of(dem.path))
    return DemTilesOut(
        crs=proj_string(matrix.grid.crs),
        crs_wkt=matrix.grid.crs,
        extent=list(matrix.extent),
        origin=list(matrix.origin),
        tile_size=TILE_SIZE,
        max_zoom=matrix.max_zoom,
        resolutions=matrix.resolutions(),
        url=f"/api/dems/{dem.id}/tiles/{{z}}/{{x}}/{{y}}.png",
        styles=list(STYLES),
        layers=list(LAYERS),
    )


@router.get(
    "/{dem_id}/tiles/{z}/{x}/{y}.png",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}},
    summary="One map tile (PNG)",
)
def tile(
    dem: DemDep,
    z: int,
    x: int,
    y: int,
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    pipeline: PipelineDep,
    style: StyleName = "hillshade",
    azimuth: Annotated[float, Query(ge=0, le=360, description="sun, deg from north")] = 315.0,
    elevation: Annotated[float, Query(ge=0, le=90, description="sun, deg")] = 45.0,
    layer: LayerName = "dem",
    reference: ReferenceQuery = None,
) -> Response:
    """A 256 x 256 RGBA PNG, transparent where there is no value. ``layer=reference``
    draws the reference reprojected onto the same tile pixels; ``style=difference`` is
    DEM - reference on a diverging scale fixed per DEM (see the legend). 404 for a tile
    outside the matrix, 422 when the style or layer needs a reference the DEM lacks."""
    with answers():
        ref, _ = reference_path(dem, reference, session, settings, pipeline)
        wanted = tile_request(dem.path, ref, z, x, y, Style(style, azimuth, elevation), layer)
    return cached(
        request, wanted.etag, TILE_CACHE, "image/png", lambda: render_tile(wanted), keep=True
    )


@router.get("/{dem_id}/legend", response_model=LegendOut, summary="A style's colour scale")
def legend(
    dem: DemDep,
    session: SessionDep,
    settings: SettingsDep,
    pipeline: PipelineDep,
    style: StyleName = "hillshade",
    reference: ReferenceQuery = None,
) -> LegendOut:
    """Colour stops and limits with units: shades 0..1, heights (m) for colour relief,
    slope (deg), DEM - reference (m) symmetric about 0 for the difference."""
    with answers():
        ref, _ = reference_path(dem, reference, session, settings, pipeline)
        return LegendOut(**style_legend(dem.path, ref, Style(style)))


@router.post(
    "/{dem_id}/profile",
    response_model=ProfileOut,
    responses={200: {"content": {"text/csv": {}}}},
    summary="Sample a profile",
)
def profile(
    dem: DemDep,
    body: ProfileIn,
    session: SessionDep,
    settings: SettingsDep,
    pipeline: PipelineDep,
    format: Literal["json", "csv"] = "json",
):
    """The DEM and the reference sampled along the line every ``spacing_m`` (bilinear at
    cell centres; null at no-data), and the figures of the difference; ``?format=csv``
    returns the samples as text/csv. 422 for one vertex, a line off the DEM, a reference
    in another body's CRS, or a spacing that gives more samples than the limit."""
    with answers():
        ref, ref_id = reference_path(dem, body.reference, session, settings, pipeline)
        crs = dem_info(dem.path).grid.crs
        if ref is not None:
            dem_info(ref)  # refuses a reference whose CRS is not lunar and metric
        vertices = line_vertices(crs, body.line, body.lonlat)
        spacing = body.spacing_m or grid_of(dem.path).posting_m
        sampled = sample_profile(dem.path, ref, vertices, spacing, crs)
    if format == "csv":
        return Response(
            profile_csv(sampled, crs),
            media_type="text/csv",
            headers={"Content-Disposition": 'attachment; filename="profile.csv"'},
        )
    payload = {
        "samples": sample_records(sampled, crs),
        "figures": _figures(sampled),
        "spacing_m": spacing,
        "reference": ref_id,
        "reference_name": ref.name if ref is not None else None,
    }  # ProfileOut, encoded fast
    return Response(msgspec.json.encode(payload), media_type="application/json")


@router.get(
    "/{dem_id}/profiles",
    response_model=list[SavedProfileOut],
    summary="Profiles saved with the DEM",
)
def saved_profiles(dem: DemDep, settings: SettingsDep) -> list[SavedProfileOut]:
    """The saved profiles, oldest first, in lon/lat and in the DEM's map metres."""
    collection = saved.load_profiles(saved.profiles_file(settings.data_dir, dem))
    return [_saved_out(feature, grid_of(dem.path).crs) for feature in collection["features"]]


@router.post(
    "/{dem_id}/profiles",
    response_model=SavedProfileOut,
    status_code=201,
    summary="Save a profile with the DEM",
)
def save_profile(dem: DemDep, body: SavedProfileIn, settings: SettingsDep) -> SavedProfileOut:
    """Store a named profile in the DEM's profiles GeoJSON (for a job DEM: the job folder's
    ``profiles.geojson``, usable as the offset stage's ``transects``); 422 unless the line
    has two vertices or more and crosses the DEM."""
    crs = grid_of(dem.path).crs
    with answers():
        vertices = line_vertices(crs, body.line, body.lonlat)
        check_line(dem.path, vertices, crs, grid_of(dem.path).posting_m)
    feature = saved.add_profile(
        saved.profiles_file(settings.data_dir, dem),
        body.name,
        saved.map_to_lonlat(vertices, crs),
        dem.id,
    )
    return _saved_out(feature, crs)


@router.delete("/{dem_id}/profiles/{profile_id}", status_code=204, summary="Delete a saved profile")
def delete_profile(dem: DemDep, profile_id: str, settings: SettingsDep) -> Response:
    """Remove one saved profile; 404 when the DEM has no such profile."""
    if not saved.delete_profile(saved.profiles_file(settings.data_dir, dem), profile_id):
        raise HTTPException(
            404,
            f"no saved profile {profile_id!r} on {dem.id}: list them "
            f"with GET /api/dems/{dem.id}/profiles",
        )
    return Response(status_code=204)


def get_viewer(request: Request) -> Viewer:
    """The application's viser view (created on first use, started on first scene)."""
    state = request.app.state
    with _viewer_lock:
        if getattr(state, "view3d", None) is None:
            state.view3d = Viewer(listen_host(state.settings), state.settings.viser_port)
    return state.view3d


@router.post("/{dem_id}/view3d", response_model=View3dOut, summary="Show the DEM in 3D")
def view3d(
    dem: DemDep,
    body: View3dIn,
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    pipeline: PipelineDep,
) -> View3dOut:
    """Load the DEM's scene into the viser view (one scene for every viewer of this app:
    loading another DEM replaces it) and return the client's address. viser has no access
    control: it listens on loopback unless OHRC_VISER_HOST says otherwise when the app
    uses access tokens (``server.review.view3d``)."""
    with answers():
        ref, _ = reference_path(dem, body.reference, session, settings, pipeline)
        scene = build_scene(
            dem, ref, settings.data_dir, body.triangle_budget, body.texture, settings.allowed_roots
        )
    viewer = get_viewer(request)
    shown = viewer.show(scene, body.exaggeration)
    return View3dOut(
        url=viewer.url(request.url.hostname),
        vertices=shown.vertices,
        faces=shown.faces,
        texture_size=list(shown.texture_size),
        reference=scene.reference is not None,
        profiles=len(scene.profiles),
        cameras=len(scene.cameras),
        notes=scene.notes,
    )


def _job(session: SessionDep, dem: DemRef) -> Job | None:
    return session.get(Job, dem.job_id) if dem.job_id else None


def _readable(dem: DemRef, settings: Settings) -> bool:
    """Whether the DEM's file lies inside the archive roots and the data directory."""
    try:
        real_file(dem.path, settings.allowed_roots, "DEM")
    except FileRefused:
        return False
    return True


def _finite(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def _figures(profile: Profile) -> dict:
    return {
        name: value if name == "count" else _finite(value)
        for name, value in profile.figures().items()
    }


def _saved_out(feature: dict, crs: str) -> SavedProfileOut:
    lonlat = np.asarray(feature["geometry"]["coordinates"], dtype=np.float64)
    line = lonlat_to_map(lonlat[:, 0], lonlat[:, 1], crs)
    props = feature["properties"]
    return SavedProfileOut(
        id=props["id"],
        name=props["name"],
        dem=props["dem"],
        created=props["created"],
        lonlat=lonlat.tolist(),
        line=line.tolist(),
    )
