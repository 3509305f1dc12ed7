"""Turning a job request into a pipeline spec, checked against the catalog before queueing.

The request names catalogued products (or a catalogued pair); the spec names their label
files, and the ISDs of cameras built at ingest (``<side>_camera``). Every check fails with
``JobRequestError`` naming the request field at fault: an unknown pair or product, a
product without its image or a valid camera (the message says how to give it one), a
window outside its image, an unknown reference DTM, stage or parameter (the pipeline's own
validation decides which parameters exist and what values they take).

A mosaic request names DEMs by the ids the app lists (``server.review.dems``), never by
path; the spec names their files. Its checks name the field too: an unknown DEM, one given
twice, a DEM or DTM of another body, a reference that is not a reference DTM, a grid too
large to build.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from pipeline.errors import OhrcError
from pipeline.parameters import ParameterError
from pipeline.stage import stage_range
from server.catalog.checks import checked_window, processing_problem
from server.core.file_access import FileRefused, real_file
from server.core.limits import MAX_TRANSECT_NUMBERS, count_numbers
from server.core.models import Pair, Product, ReferenceDtm
from server.jobs.pipelines import JobPipeline
from server.jobs.schemas import JobRequest, MosaicRequest
from server.review.dems import DemNotFound, DemRef, resolve_dem, resolve_reference
from server.review.rasters import dem_info

REQUEST_FIELDS = (
    "left",
    "right",
    "left_window",
    "right_window",
    "reference_dtm",
    "stages",
    "left_camera",
    "right_camera",
)
"""Request fields and catalog-made spec entries: not accepted among the parameters."""


class JobRequestError(ValueError):
    """A request field is wrong: ``loc`` names it (as in FastAPI's 422 answers)."""

    def __init__(self, loc: tuple[str | int, ...], message: str) -> None:
        super().__init__(message)
        self.loc = loc


@dataclass(frozen=True)
class PreparedJob:
    """What the queue stores for a valid request."""

    spec: dict[str, Any]
    left_id: str | None
    right_id: str | None
    pair_id: int | None
    selection: str | None


def prepare(session: Session, request: JobRequest, pipeline: JobPipeline) -> PreparedJob:
    """Check ``request`` against the catalog and the pipeline; raise JobRequestError."""
    left_id, right_id = _pair(session, request)
    if left_id == right_id:
        raise JobRequestError(
            ("right",), f"right is {right_id!r} again: a stereo pair needs two different images"
        )
    spec: dict[str, Any] = {}
    for side, product_id in (("left", left_id), ("right", right_id)):
        product = _product(session, side, product_id)
        assert product.camera is not None  # _product refuses a product without one
        spec[side] = product.label_path
        if product.camera.built_isd:
            spec[f"{side}_camera"] = product.camera.built_isd
        window = getattr(request, f"{side}_window")
        if window is not None:
            _check_window(window, product, f"{side}_window")
            spec[f"{side}_window"] = window
    if request.reference_dtm is not None:
        spec["reference_dtm"] = _reference_dtm(session, request.reference_dtm)
    for name, value in request.parameters.items():
        if name in REQUEST_FIELDS:
            raise JobRequestError(
                ("parameters", name), f"give {name} as a field of the request, not a parameter"
            )
        spec[name] = value
    transects = request.parameters.get("transects")
    if transects is not None and count_numbers(transects) > MAX_TRANSECT_NUMBERS:
        raise JobRequestError(
            ("parameters", "transects"),
            f"the transects hold {count_numbers(transects):,} numbers: at "
            f"most {MAX_TRANSECT_NUMBERS:,} ({MAX_TRANSECT_NUMBERS // 2:,} "
            "vertices)",
        )
    try:
        selected = stage_range(list(pipeline.stages), request.stages)
    except OhrcError as exc:
        raise JobRequestError(("stages",), str(exc)) from exc
    try:
        spec = pipeline.validate(spec)
    except ParameterError as exc:
        loc = (exc.field,) if exc.field in REQUEST_FIELDS else ("parameters", exc.field)
        raise JobRequestError(loc, str(exc)) from exc
    selection = None if request.stages is None else f"{selected[0].name}..{selected[-1].name}"
    return PreparedJob(spec, left_id, right_id, request.pair_id, selection)


def _pair(session: Session, request: JobRequest) -> tuple[str, str]:
    """The left and right product ids, from the request or its catalogued pair."""
    if request.pair_id is not None:
        pair = session.get(Pair, request.pair_id)
        if pair is None:
            raise JobRequestError(
                ("pair_id",),
                f"no pair {request.pair_id} in the catalog: list pairs with GET /api/pairs",
            )
        for side, given, stored in (
            ("left", request.left, pair.left_id),
            ("right", request.right, pair.right_id),
        ):
            if given is not None and given != stored:
                raise JobRequestError(
                    (side,),
                    f"pair {pair.id} has {side} {stored!r}, not "
                    f"{given!r}: give the pair or the products",
                )
        return pair.left_id, pair.right_id
    return _required("left", request.left), _required("right", request.right)


def _required(side: str, product_id: str | None) -> str:
    if product_id is None:
        raise JobRequestError((side,), f"{side} is required: a product id, or give pair_id")
    return product_id


def _product(session: Session, side: str, product_id: str) -> Product:
    """The catalogued product, which must have its image and a valid camera."""
    product = session.get(Product, product_id)
    if product is None:
        raise JobRequestError(
            (side,),
            f"no product {product_id!r} in the catalog: list ids "
            "with GET /api/products or ingest its folder",
        )
    problem = processing_problem(product)
    if problem is not None:
        raise JobRequestError((side,), problem)
    return product


def _check_window(values: list[int], product: Product, name: str) -> None:
    try:
        checked_window(values, product, name)
    except OhrcError as exc:
        raise JobRequestError((name,), str(exc)) from exc


def _reference_dtm(session: Session, reference: int | str) -> str:
    """The path of the catalogued reference DTM given by id or path."""
    if isinstance(reference, int):
        dtm = session.get(ReferenceDtm, reference)
    else:
        dtm = session.scalar(
            select(ReferenceDtm).where(
                ReferenceDtm.path.in_({reference, str(Path(reference).resolve())})
            )
        )
    if dtm is None:
        raise JobRequestError(
            ("reference_dtm",),
            f"no reference DTM {reference!r} in the "
            "catalog: list them with GET "
            "/api/reference-dtms",
        )
    return dtm.path


def prepare_mosaic(
    session: Session,
    request: MosaicRequest,
    data_dir: Path,
    folders: Mapping[str, str],
    roots: Sequence[Path],
) -> PreparedJob:
    """The spec of a mosaic job (``pipeline.pipelines.mosaic``) from the DEMs the app lists
    (``folders``: the job pipeline's stage folders), each file inside ``roots``
    (``server.core.file_access``) before it is read; raise JobRequestError naming the field."""
    from pipeline.pipelines import mosaic  # open3d: imported when first needed

    dems: list[DemRef] = []
    for index, dem_id in enumerate(request.dems):
        dem = _listed_dem(session, data_dir, folders, roots, dem_id, ("dems", index))
        twice = next((i for i, other in enumerate(dems) if _same_file(other, dem)), None)
        if twice is not None:
            raise JobRequestError(
                ("dems", index), f"{dem_id!r} is the DEM of dems[{twice}] again: give each DEM once"
            )
        dems.append(dem)
    reference = None
    if request.reference_dtm is not None:
        reference = _mosaic_reference(
            session, data_dir, folders, roots, request.reference_dtm, dems
        )
    spec = {
        "kind": mosaic.KIND,
        "name": request.name,
        "dems": [str(dem.path) for dem in dems],
        "dem_ids": [dem.id for dem in dems],
        "reference_dtm": str(reference.path) if reference else None,
        "reference_id": reference.id if reference else None,
        "blend_px": request.blend_px,
        "posting_m": request.posting_m,
    }
    try:
        spec = mosaic.validate_mosaic_spec(spec)
    except ParameterError as exc:
        loc = (exc.field,) if exc.field in MosaicRequest.model_fields else ()
        raise JobRequestError(loc, str(exc)) from exc
    try:
        mosaic.check_memory(spec, mosaic.grid_of(spec))
    except OhrcError as exc:
        raise JobRequestError(("posting_m",), str(exc)) from exc
    return PreparedJob(spec, None, None, None, None)


def _listed_dem(
    session: Session,
    data_dir: Path,
    folders: Mapping[str, str],
    roots: Sequence[Path],
    dem_id: str,
    loc: tuple[str | int, ...],
) -> DemRef:
    """The DEM ``dem_id`` names, inside ``roots`` and in a lunar map projection."""
    try:
        dem = resolve_dem(session, data_dir, folders, dem_id)
        real_file(dem.path, roots, "DEM")
        dem_info(dem.path)  # refuses another body's CRS, or none, with the reason
    except (DemNotFound, OhrcError, FileRefused) as exc:
        raise JobRequestError(loc, str(exc)) from exc
    return dem


def _mosaic_reference(
    session: Session,
    data_dir: Path,
    folders: Mapping[str, str],
    roots: Sequence[Path],
    reference: int | str,
    dems: list[DemRef],
) -> DemRef:
    """The reference DTM (``dtm:<id>`` or its number) beneath the mosaic's DEMs."""
    loc = ("reference_dtm",)
    try:
        dtm = resolve_reference(session, data_dir, folders, reference)
    except DemNotFound as exc:
        raise JobRequestError(loc, str(exc)) from exc
    if dtm.kind != "dtm":
        raise JobRequestError(
            loc,
            f"{dtm.id!r} is not a reference DTM: give a dtm:<id> of "
            "GET /api/dems, or put this DEM among dems",
        )
    if any(_same_file(dem, dtm) for dem in dems):
        raise JobRequestError(
            loc, f"{dtm.id!r} is also among dems: give it once, as dems or as reference_dtm"
        )
    return _listed_dem(session, data_dir, folders, roots, dtm.id, loc)


def _same_file(first: DemRef, second: DemRef) -> bool:
    return first.path.resolve() == second.path.resolve()
