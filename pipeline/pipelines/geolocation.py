"""The geolocation correction a stereo job applied: what its align stage moved the DEM by
to put it on the reference DTM, read from ``70-align/done.json`` and
``70-align/transform.json``.

The shift is the fitted rigid transform's translation in the DEM's map frame (x east,
y north, z up, metres) and its rotation (deg); the confidence is the coarse search's
(the next candidate's NMAD over the winner's: 1 is ambiguous, 1.5 and above clear). The
residuals are DEM - reference before and after (median, NMAD, RMSE, m). A validate
stage's "horizontal offset" is what remains after this shift, not the geolocation error
of the supplied cameras: this record is that error.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pipeline.stage import read_done

ALIGN_FOLDER = "70-align"


def applied_shift(job_dir: Path) -> dict[str, Any] | None:
    """The align stage's correction of a job folder; None when the job ran no align
    stage. ``aligned`` is False (with the ``reason``) when it kept the DEM in place."""
    folder = Path(job_dir) / ALIGN_FOLDER
    done = read_done(folder)
    if done is None:
        return None
    figures = done.get("figures", {})
    transform_path = folder / "transform.json"
    transform = json.loads(transform_path.read_text()) if transform_path.is_file() else {}
    aligned = bool(figures.get("aligned"))
    record: dict[str, Any] = {
        "aligned": aligned,
        "reason": figures.get("reason") or figures.get("skipped"),
        "east_m": None,
        "north_m": None,
        "horizontal_m": None,
        "vertical_m": None,
        "rotation_deg": None,
        "confidence": figures.get("coarse_confidence"),
        "icp_rmse_m": figures.get("icp_rmse_m"),
        "residual_before": figures.get("residual_before"),
        "residual_after": figures.get("residual_after"),
    }
    if aligned:
        east, north, up = (float(v) for v in figures["translation_m"])
        record.update(
            east_m=east,
            north_m=north,
            horizontal_m=float(figures.get("horizontal_shift_m", (east**2 + north**2) ** 0.5)),
            vertical_m=up,
            rotation_deg=float(figures["rotation_deg"]),
        )
    record["matrix"] = transform.get("matrix")
    return record
