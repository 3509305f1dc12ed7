"""The stereo pipeline: its stages in order, and the job spec they read (DESIGN 6, 10).

The spec is a plain dictionary, saved as ``job.json`` in the job folder:
``left``, ``right`` (PDS4 label paths, each with its ISD beside it), ``left_window`` and
optionally ``right_window`` (<x, y, width, height> full-image pixels; proposed when
absent), and optional parameters (see ``PARAMETERS``).
"""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from pipeline import (align, bundle, crop, fill, grid, match, mosaic, offset, stereo,
                      triangulate, validate)
from pipeline.errors import OhrcError
from pipeline.fileio import existing_file
from pipeline.stage import Progress, Stage, run_stages

WINDOWS = ("left", "right", "left_window", "right_window", "ground_height_m",
           "geolocation_tolerance_m", "reference_dtm")

STAGES = [
    Stage("crop", "10-crop", WINDOWS, crop.run),
    Stage("match", "20-match", ("max_tie_points",), match.run, needs=("crop",)),
    Stage("bundle", "30-bundle", ("left", "right", "bundle_drift", "bundle_max_points",
                                  "bundle_dtm_constraint", "bundle_dtm_sigma_m",
                                  "reference_dtm"), bundle.run, needs=("match",)),
    Stage("stereo", "40-stereo", ("matcher", "ncc_radius", "min_ncc", "disparity_margin_px",
                                  "speckle_px", "shadow_fraction"),
          stereo.run, needs=("crop", "bundle")),
    Stage("triangulate", "50-triangulate", ("left", "right"), triangulate.run,
          needs=("crop", "bundle", "stereo")),
    Stage("grid", "60-grid", ("posting_m", "search_radius_m"), grid.run,
          needs=("triangulate",)),
    Stage("align", "70-align", ("reference_dtm", "align_search_m", "align_repass",
                                "repass_search_radius_m"), align.run,
          needs=("grid", "triangulate"), uses=("stereo", "crop", "bundle")),
    Stage("offset", "75-offset", ("reference_dtm", "transects"), offset.run, needs=("align",)),
    Stage("fill", "80-fill", ("reference_dtm",), fill.run, needs=("offset",)),
    Stage("mosaic", "90-mosaic", ("reference_dtm", "blend_px"), mosaic.run, needs=("offset",)),
    Stage("validate", "95-validate", ("reference_dtm", "transects"), validate.run,
          needs=("offset", "grid", "fill"), uses=("crop", "bundle")),
]

PARAMETERS: dict[str, type | tuple[type, ...]] = {
    "ground_height_m": (int, float), "geolocation_tolerance_m": (int, float),
    "reference_dtm": str,
    "max_tie_points": int, "bundle_drift": bool, "bundle_max_points": int, "stages": str,
    "bundle_dtm_constraint": bool, "bundle_dtm_sigma_m": (int, float),
    "matcher": str, "ncc_radius": int, "min_ncc": (int, float), "disparity_margin_px": int,
    "speckle_px": int, "shadow_fraction": (int, float),
    "posting_m": (int, float), "search_radius_m": (int, float),
    "align_search_m": (int, float), "align_repass": bool,
    "repass_search_radius_m": (int, float), "transects": (dict, list), "blend_px": int,
}
"""Optional spec entries and their types."""
REQUIRED = ("left", "right", "left_window")
MATCHERS = ("ncc", "sgbm")


def validate_spec(spec: dict[str, Any]) -> dict[str, Any]:
    """A copy of the spec with paths made absolute; raise OhrcError naming a bad field."""
    known = set(REQUIRED) | {"right_window"} | set(PARAMETERS)
    unknown = sorted(set(spec) - known)
    if unknown:
        raise OhrcError(f"unknown job parameter(s): {', '.join(unknown)}")
    for name in REQUIRED:
        if spec.get(name) is None:
            raise OhrcError(f"{name} is required")
    out = dict(spec)
    for name in ("left", "right", "reference_dtm"):
        if out.get(name) is None:
            continue
        out[name] = existing_file(out[name], name)
    for name, kind in PARAMETERS.items():
        value = out.get(name)
        if value is not None and (not isinstance(value, kind) or isinstance(value, bool)
                                  and kind is not bool):
            raise OhrcError(f"{name} must be {_type_name(kind)}, got {value!r}")
    if out.get("matcher") not in (None, *MATCHERS):
        raise OhrcError(f"matcher must be one of {', '.join(MATCHERS)}, got {out['matcher']!r}")
    crop.Window.of(out["left_window"], "left_window")
    if out.get("right_window") is not None:
        crop.Window.of(out["right_window"], "right_window")
    return out


def _type_name(kind) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if float in kinds:
        return "a number"
    return {int: "a whole number", bool: "true or false", str: "text",
            dict: "a GeoJSON object or a list of them"}[kinds[0]]


def run_pipeline(spec: dict[str, Any], job_dir: Path, *, selection: str | None = None,
                 progress: Progress | None = None, cancelled: Callable[[], bool] | None = None,
                 client: Any = None) -> dict[str, dict[str, Any]]:
    """Validate the spec and run the selected stages (``FIRST..LAST``, default all)."""
    spec = validate_spec(spec)
    return run_stages(STAGES, spec, Path(job_dir), selection=selection or spec.get("stages"),
                      progress=progress, cancelled=cancelled, client=client)
