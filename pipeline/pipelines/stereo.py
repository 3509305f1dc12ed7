"""The stereo pipeline: its stages in order, and the job spec they read (docs/architecture.md,
Stages and Parameters).

The spec is a plain dictionary, saved as ``job.json`` in the job folder:
``left``, ``right`` (PDS4 label paths, each with its ISD beside it unless ``left_camera``,
``right_camera`` name another: a camera built at ingest), ``left_window`` and optionally
``right_window`` (<x, y, width, height> full-image pixels; proposed when
absent), and optional parameters (see ``PARAMETERS``).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from pipeline.errors import OhrcError
from pipeline.fileio import existing_file
from pipeline.formats.product import Window
from pipeline.parameters import Parameter, ParameterError, resolve
from pipeline.stage import Progress, Stage, declared, run_stages, stage_range
from pipeline.stages import (
    align,
    bundle,
    crop,
    fill,
    grid,
    match,
    mosaic,
    offset,
    stereo,
    triangulate,
    validate,
)

CAMERAS = ("left_camera", "right_camera")
"""Spec entries naming ISDs that are not beside the labels
(``pipeline.formats.product.open_side``)."""
PRODUCTS = ("left", "right", *CAMERAS, "left_window", "right_window", "reference_dtm")
"""Spec entries that name the inputs: products (label paths, ISDs), crop windows, the DTM."""

STAGES = [
    Stage("crop", "10-crop", PRODUCTS, crop.run, crop.PARAMETERS),
    Stage("match", "20-match", (), match.run, match.PARAMETERS, needs=("crop",)),
    Stage(
        "bundle",
        "30-bundle",
        ("left", "right", *CAMERAS, "reference_dtm"),
        bundle.run,
        bundle.PARAMETERS,
        needs=("match",),
    ),
    Stage("stereo", "40-stereo", (), stereo.run, stereo.PARAMETERS, needs=("crop", "bundle")),
    Stage(
        "triangulate",
        "50-triangulate",
        ("left", "right", *CAMERAS),
        triangulate.run,
        needs=("crop", "bundle", "stereo"),
    ),
    Stage("grid", "60-grid", (), grid.run, grid.PARAMETERS, needs=("triangulate",)),
    Stage(
        "align",
        "70-align",
        ("reference_dtm",),
        align.run,
        align.PARAMETERS,
        needs=("grid", "triangulate"),
        uses=("stereo", "crop", "bundle"),
    ),
    Stage(
        "offset", "75-offset", ("reference_dtm",), offset.run, offset.PARAMETERS, needs=("align",)
    ),
    Stage("fill", "80-fill", ("reference_dtm",), fill.run, needs=("offset",)),
    Stage(
        "mosaic", "90-mosaic", ("reference_dtm",), mosaic.run, mosaic.PARAMETERS, needs=("offset",)
    ),
    Stage(
        "validate",
        "95-validate",
        ("reference_dtm",),
        validate.run,
        (offset.TRANSECTS,),
        needs=("offset", "grid", "fill"),
        uses=("crop", "bundle"),
    ),
]

STAGE_RANGE = Parameter(
    "stages",
    "string",
    None,
    "the stages to run, FIRST..LAST or one name",
    affects_output=False,
    advanced=False,
    derived="every stage",
)
PARAMETERS = [*declared(STAGES), STAGE_RANGE]
"""Every job parameter of the stereo pipeline, in stage order."""
REQUIRED = ("left", "right", "left_window")


def validate_spec(spec: dict[str, Any]) -> dict[str, Any]:
    """The spec resolved: paths made absolute, every parameter checked or set to its
    default; ParameterError naming the field at fault."""
    known = {*PRODUCTS, *(p.name for p in PARAMETERS)}
    unknown = sorted(set(spec) - known)
    if unknown:
        raise ParameterError(unknown[0], f"unknown job parameter(s): {', '.join(unknown)}")
    for name in REQUIRED:
        if spec.get(name) is None:
            raise ParameterError(name, f"{name} is required")
    out = dict(spec)
    try:
        for name in ("left", "right", *CAMERAS, "reference_dtm"):
            if out.get(name) is not None:
                out[name] = existing_file(out[name], name)
        for name in ("left_window", "right_window"):
            if out.get(name) is not None:
                Window.of(out[name], name)
    except OhrcError as exc:
        raise ParameterError(name, str(exc)) from None
    out = resolve(PARAMETERS, out)
    try:
        stage_range(STAGES, out["stages"])
    except OhrcError as exc:
        raise ParameterError("stages", str(exc)) from None
    return out


def run_pipeline(
    spec: dict[str, Any],
    job_dir: Path,
    *,
    selection: str | None = None,
    progress: Progress | None = None,
    cancelled: Callable[[], bool] | None = None,
    client: Any = None,
) -> dict[str, dict[str, Any]]:
    """Validate the spec and run the selected stages (``FIRST..LAST``, default all)."""
    spec = validate_spec(spec)
    return run_stages(
        STAGES,
        spec,
        Path(job_dir),
        selection=selection or spec.get("stages"),
        progress=progress,
        cancelled=cancelled,
        client=client,
    )
