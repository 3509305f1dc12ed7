"""Turning a job request into a pipeline spec, checked against the catalog before queueing.

The request names catalogued products (or a catalogued pair); the spec names their label
files. Every check fails with ``JobRequestError`` naming the request field at fault: an
unknown pair or product, a product without its image or a valid camera, a window outside
its image, an unknown reference DTM, stage or parameter (the pipeline's own validation
decides which parameters exist and what values they take).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from pipeline.errors import OhrcError
from pipeline.stage import stage_range
from server.checks import checked_window, processing_problem
from server.jobs.runner import JobPipeline
from server.jobs.schemas import JobRequest
from server.models import Pair, Product, ReferenceDtm

REQUEST_FIELDS = ("left", "right", "left_window", "right_window", "reference_dtm", "stages")
"""Request fields that are also spec entries: not accepted among the parameters."""


class JobRequestError(ValueError):
    """A request field is wrong: ``loc`` names it (as in FastAPI's 422 answers)."""

    def __init__(self, loc: tuple[str, ...], message: str) -> None:
        super().__init__(message)
        self.loc = loc


@dataclass(frozen=True)
class PreparedJob:
    """What the queue stores for a valid request."""

    spec: dict[str, Any]
    left_id: str
    right_id: str
    pair_id: int | None
    selection: str | None


def prepare(session: Session, request: JobRequest, pipeline: JobPipeline) -> PreparedJob:
    """Check ``request`` against the catalog and the pipeline; raise JobRequestError."""
    left_id, right_id = _pair(session, request)
    spec: dict[str, Any] = {}
    for side, product_id in (("left", left_id), ("right", right_id)):
        product = _product(session, side, product_id)
        spec[side] = product.label_path
        window = getattr(request, f"{side}_window")
        if window is not None:
            _check_window(window, product, f"{side}_window")
            spec[f"{side}_window"] = window
    if request.reference_dtm is not None:
        spec["reference_dtm"] = _reference_dtm(session, request.reference_dtm)
    for name, value in request.parameters.items():
        if name in REQUEST_FIELDS:
            raise JobRequestError(("parameters", name),
                                  f"give {name} as a field of the request, not a parameter")
        spec[name] = value
    try:
        selected = stage_range(list(pipeline.stages), request.stages)
    except OhrcError as exc:
        raise JobRequestError(("stages",), str(exc)) from exc
    try:
        spec = pipeline.validate(spec)
    except OhrcError as exc:
        raise JobRequestError(_field_named(str(exc), spec), str(exc)) from exc
    selection = None if request.stages is None else f"{selected[0].name}..{selected[-1].name}"
    return PreparedJob(spec, left_id, right_id, request.pair_id, selection)


def _pair(session: Session, request: JobRequest) -> tuple[str, str]:
    """The left and right product ids, from the request or its catalogued pair."""
    if request.pair_id is not None:
        pair = session.get(Pair, request.pair_id)
        if pair is None:
            raise JobRequestError(("pair_id",), f"no pair {request.pair_id} in the catalog: "
                                                "list pairs with GET /api/pairs")
        for side, given, stored in (("left", request.left, pair.left_id),
                                    ("right", request.right, pair.right_id)):
            if given is not None and given != stored:
                raise JobRequestError((side,), f"pair {pair.id} has {side} {stored!r}, not "
                                               f"{given!r}: give the pair or the products")
        return pair.left_id, pair.right_id
    for side in ("left", "right"):
        if getattr(request, side) is None:
            raise JobRequestError((side,), f"{side} is required: a product id, or give "
                                           "pair_id")
    return request.left, request.right


def _product(session: Session, side: str, product_id: str) -> Product:
    """The catalogued product, which must have its image and a valid camera."""
    product = session.get(Product, product_id)
    if product is None:
        raise JobRequestError((side,), f"no product {product_id!r} in the catalog: list ids "
                                       "with GET /api/products or ingest its folder")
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
        dtm = session.scalar(select(ReferenceDtm).where(
            ReferenceDtm.path.in_({reference, str(Path(reference).resolve())})))
    if dtm is None:
        raise JobRequestError(("reference_dtm",), f"no reference DTM {reference!r} in the "
                                                  "catalog: list them with GET "
                                                  "/api/reference-dtms")
    return dtm.path


def _field_named(message: str, spec: dict[str, Any]) -> tuple[str, ...]:
    """The request field a pipeline validation message is about: the spec entry it starts
    with, else the first one it mentions; () when it names none."""
    first = re.match(r"\w+", message)
    names = [first.group()] if first and first.group() in spec else []
    names += sorted((n for n in spec if re.search(rf"\b{re.escape(n)}\b", message)),
                    key=message.find)
    if not names:
        return ()
    return (names[0],) if names[0] in REQUEST_FIELDS else ("parameters", names[0])
