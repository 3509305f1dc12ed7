"""The report of one or more finished jobs (regions): JSON figures and one self-contained
HTML page, shaped like the source study's tables and plots.

Per region (a job folder that ran through validate): the pair geometry read from the job's
labels and cameras (pipeline.pairs: B/H, convergence direct and 2 arctan(B/H / 2), altitude
H, GSD, sun elevation and azimuth, over the centroid of the common footprint), the vertical
accuracy from ``95-validate/figures.json`` (RMSE with the bias, and the standard deviation
after bias removal that the study calls its RMSE, at native resolution and at the NAC
posting), the void fraction with a flag above ``VOID_FRACTION_HIGH`` (20 % of the DEM's
footprint), and each stage's time from its ``done.json``. Plots (matplotlib, Agg canvas,
PNG embedded as base64): OHRC and NAC hillshades side by side on the OHRC grid, the
difference map (diverging colours, limits symmetric at the 98th percentile of |d|) with its
colour bar, the landing-site hazard map (slope and roughness of planes over 2 m and 5 m
lander baselines, thresholds 15 deg and 0.3 m: ``pipeline.geometry.hazards``), and the
profiles (OHRC red, NAC green). The hillshades and the difference map are drawn from the
rasters averaged onto at most ``PLOT_CELLS`` cells (the whole raster when smaller); the
hazards are fitted by bands of rows (``hazards``). The geolocation table leads: what the
align stage moved the DEM by (``pipeline.pipelines.geolocation``) beside the residual
offset after it. A
region without a NAC DTM shows its hillshade alone and says that it has no NAC validation
(and why: no NAC DTM, or one that the validate stage could not use, whose warning the page
repeats).
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from rasterio.transform import array_bounds

from pipeline.errors import OhrcError
from pipeline.fileio import atomic_output
from pipeline.formats.product import open_side
from pipeline.formats.raster import (
    Grid,
    band_grids,
    hillshade,
    read_dem,
    read_dem_rows,
    resample_onto,
)
from pipeline.geometry.hazards import (
    fit_figures,
    fractions_of,
    hazard_counts,
    hazard_map,
    plane_fit,
    window_cells,
)
from pipeline.geometry.stats import Summary
from pipeline.pairs import View, find_pairs
from pipeline.pipelines.geolocation import applied_shift
from pipeline.pipelines.stereo import STAGES
from pipeline.stage import read_done
from pipeline.stages.validate import VOID_FRACTION_HIGH, json_safe

PLOT_CELLS = 1_000_000
"""Most cells a map plot draws: a larger raster is averaged onto a coarser grid
(``read_dem``), so that memory does not grow with it (a 4.2-inch panel at 90 dpi shows
about 380 pixels a side)."""
HAZARD_BASELINES_M = (2.0, 5.0)
HAZARD_MAX_SLOPE_DEG = 15.0
HAZARD_MAX_ROUGHNESS_M = 0.3
HAZARD_COLOURS = ("#2ea043", "#ff9800", "#e53935", "#d81bc4")
"""Safe, slope, roughness, both (the review's overlay colours)."""
GEOMETRY_FIELDS = (
    "centroid_lon",
    "centroid_lat",
    "height_m",
    "baseline_m",
    "b_over_h",
    "convergence_deg",
    "convergence_approx_deg",
    "gsd1_m",
    "gsd2_m",
    "sun_elevation_min_deg",
    "sun_azimuth1_deg",
    "sun_azimuth2_deg",
    "incidence_diff_deg",
    "geometry_source",
)


class ReportError(OhrcError):
    """A folder that is not a job that ran through the validate stage."""


def pair_geometry(spec: dict[str, Any]) -> dict[str, Any]:
    """The pair's geometry (pipeline.pairs figures named in GEOMETRY_FIELDS) from the job's
    labels and the cameras beside them; a ``note`` instead when they cannot be read."""
    try:
        views = [
            View.from_label(p.label, p.camera)
            for p in (open_side(spec, "left"), open_side(spec, "right"))
        ]
        records = find_pairs(views).records()
    except (OhrcError, OSError, KeyError) as exc:
        return {"note": f"pair geometry unavailable: {exc}"}
    if not records:
        return {"note": "the two products' footprints do not overlap"}
    record = records[0].__dict__
    return {name: record[name] for name in GEOMETRY_FIELDS}


def region(job_dir: Path) -> dict[str, Any]:
    """The report's figures of one job folder (module docstring)."""
    job_dir = Path(job_dir)
    figures_path = job_dir / "95-validate" / "figures.json"
    if not (job_dir / "job.json").is_file() or not figures_path.is_file():
        raise ReportError(
            f"{job_dir} is not a job folder that ran through the validate stage "
            "(no job.json or 95-validate/figures.json): run `ohrc run` first"
        )
    spec = json.loads((job_dir / "job.json").read_text())
    validation = json.loads(figures_path.read_text())
    seconds = {}
    for stage in STAGES:
        done = read_done(job_dir / stage.folder)
        if done is not None:
            seconds[stage.name] = done["seconds"]
    has_nac = "native" in validation
    return {
        "name": job_dir.name,
        "job_dir": str(job_dir),
        "geometry": pair_geometry(spec),
        "has_nac_validation": has_nac,
        "native": validation.get("native"),
        "nac_posting": validation.get("nac_posting"),
        "horizontal_offset": validation.get("horizontal_offset"),
        "void_fraction": validation["void_fraction"],
        "void_fraction_high": validation["void_fraction"] > VOID_FRACTION_HIGH,
        "void_causes": validation.get("void_causes") or {},
        "triangulation_error": validation.get("triangulation_error"),
        "profiles": validation.get("profiles", []),
        "warnings": validation["warnings"],
        "stage_seconds": seconds,
        "total_seconds": sum(seconds.values()),
        "dem": validation["dem"],
        "reference_dtm": validation.get("reference_dtm"),
        "geolocation": applied_shift(job_dir),
        "hazards": hazards(Path(validation["dem"])),
    }


def hazards(dem_path: Path) -> dict[str, Any]:
    """The DEM's landing-site hazards at the report's baselines and thresholds: each
    baseline's slope and roughness figures, the class shares, and the hazard codes (every
    k-th row and column: at most ``PLOT_CELLS``). By bands of rows grown by the widest
    window (a cell's plane spans only its window): the shares and maxima exact, the
    percentiles on the bounded samples of pipeline.geometry.stats.Summary."""
    grid = Grid.of(dem_path)
    cells = grid.shape[0] * grid.shape[1]
    baselines = [b for b in HAZARD_BASELINES_M if b <= grid.posting_m * min(grid.shape)]
    if not baselines:
        return {"note": "the DEM is smaller than the lander baselines", "baselines": []}
    size = max(window_cells(b, grid.posting_m) for b in baselines)
    step = max(1, math.ceil(math.sqrt(cells / PLOT_CELLS)))
    spreads = [(Summary(cells), Summary(cells)) for _ in baselines]
    counts, shown = np.zeros(4, np.int64), []
    for row, band in band_grids(grid):
        bottom = min(row + band.shape[0] + size // 2, grid.shape[0])
        top = max(min(row - size // 2, bottom - size), 0)  # at least one window of rows
        bottom = min(max(bottom, top + size), grid.shape[0])
        heights = read_dem_rows(dem_path, top, bottom - top)
        keep = np.s_[row - top : row - top + band.shape[0]]
        fits = [plane_fit(heights, grid.posting_m, b) for b in baselines]
        for fit, (slope, roughness) in zip(fits, spreads):
            slope.add(fit.slope_deg[keep])
            roughness.add(fit.roughness_m[keep])
        codes = hazard_map(fits, HAZARD_MAX_SLOPE_DEG, HAZARD_MAX_ROUGHNESS_M)[keep]
        counts += hazard_counts(codes)
        shown.append(codes[(-row) % step :: step, ::step])
    return {
        "baselines": [fit_figures(fit, *spread) for fit, spread in zip(fits, spreads)],
        "fractions": fractions_of(counts),
        "codes": np.concatenate(shown),
        "extent": _extent(grid),
    }


def _png(figure: Figure) -> str:
    """A figure as a base64 PNG."""
    FigureCanvasAgg(figure)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=90, bbox_inches="tight")
    return base64.b64encode(buffer.getvalue()).decode("ascii")


def hillshade_plot(entry: dict[str, Any]) -> str:
    """OHRC and NAC hillshades side by side on the OHRC grid, averaged onto at most
    ``PLOT_CELLS`` cells (PNG, base64)."""
    heights, grid = read_dem(entry["dem"], PLOT_CELLS)
    panels = [("OHRC DEM", heights)]
    if entry["reference_dtm"]:
        panels.append(("NAC DTM", resample_onto(entry["reference_dtm"], grid)))
    figure = Figure(figsize=(4.2 * len(panels), 4.2))
    for index, (title, values) in enumerate(panels, start=1):
        axes = figure.add_subplot(1, len(panels), index)
        axes.imshow(
            hillshade(values, grid.posting_m), cmap="gray", vmin=0, vmax=1, extent=_extent(grid)
        )
        axes.set_title(f"{entry['name']}: {title}")
        axes.set_xlabel("east (m)")
        axes.set_ylabel("north (m)")
    return _png(figure)


def _extent(grid) -> tuple[float, float, float, float]:
    """(left, right, bottom, top) map metres, matplotlib's ``extent`` of a north-up grid."""
    west, south, east, north = array_bounds(*grid.shape, grid.transform)
    return west, east, south, north


def difference_plot(entry: dict[str, Any]) -> str | None:
    """The OHRC minus NAC map with a diverging, symmetric colour bar, averaged onto at
    most ``PLOT_CELLS`` cells (PNG, base64)."""
    path = Path(entry["job_dir"]) / "95-validate" / "difference.tif"
    if not path.is_file():
        return None
    difference, grid = read_dem(path, PLOT_CELLS)
    finite = difference[np.isfinite(difference)]
    limit = float(np.percentile(np.abs(finite), 98)) if finite.size else 1.0
    figure = Figure(figsize=(5.4, 4.2))
    axes = figure.add_subplot(1, 1, 1)
    image = axes.imshow(difference, cmap="RdBu_r", vmin=-limit, vmax=limit, extent=_extent(grid))
    figure.colorbar(image, ax=axes, label="OHRC - NAC (m)")
    axes.set_title(f"{entry['name']}: height difference")
    axes.set_xlabel("east (m)")
    axes.set_ylabel("north (m)")
    return _png(figure)


def profile_plots(entry: dict[str, Any]) -> list[str]:
    """One plot per profile: OHRC (red) and NAC (green) heights along the line."""
    path = Path(entry["job_dir"]) / "95-validate" / "profiles.json"
    if not path.is_file():
        return []
    plots = []
    for line in json.loads(path.read_text()):
        rows = line["rows"]
        distance = [r["distance_m"] for r in rows]
        figure = Figure(figsize=(6.4, 2.8))
        axes = figure.add_subplot(1, 1, 1)
        for key, colour, label in (("dem_m", "red", "OHRC"), ("reference_m", "green", "NAC")):
            axes.plot(
                distance,
                [np.nan if r[key] is None else r[key] for r in rows],
                color=colour,
                label=label,
                linewidth=1.0,
            )
        rmse = line["figures"]["rmse"]
        axes.set_title(
            f"{entry['name']}: profile {line['name']}"
            + (f" (RMSE {rmse:.2f} m)" if rmse is not None else "")
        )
        axes.set_xlabel("distance (m)")
        axes.set_ylabel("height (m)")
        axes.legend()
        plots.append(_png(figure))
    return plots


def hazard_plot(entry: dict[str, Any]) -> str | None:
    """The hazard map (safe, slope, roughness, both; no height white) with its legend."""
    found = entry["hazards"]
    if "codes" not in found:
        return None
    codes = np.where(found["codes"] == 255, np.nan, found["codes"].astype(float))
    figure = Figure(figsize=(6, 5))
    axes = figure.add_subplot()
    axes.imshow(
        codes,
        cmap=ListedColormap(HAZARD_COLOURS),
        vmin=-0.5,
        vmax=3.5,
        extent=found["extent"],
        interpolation="nearest",
    )
    names = ("safe", "slope > 15°", "roughness > 0.3 m", "both")
    axes.legend(
        handles=[Patch(color=c, label=n) for c, n in zip(HAZARD_COLOURS, names)],
        loc="lower right",
        fontsize=7,
    )
    baselines = " and ".join(f"{b['baseline_m']:g} m" for b in found["baselines"])
    axes.set_title(f"{entry['name']}: landing hazards over {baselines} baselines")
    axes.set_xlabel("x (m)")
    axes.set_ylabel("y (m)")
    return _png(figure)


def geolocation_table(regions: list[dict[str, Any]]) -> str:
    """What the align stage moved each DEM by (the supplied cameras' geolocation error)
    beside the residual horizontal offset the validation measured after the move."""
    rows = []
    for r in regions:
        shift = r["geolocation"] or {}
        offset = r["horizontal_offset"] or {}
        state = "aligned" if shift.get("aligned") else (shift.get("reason") or "no align stage")
        rows.append(
            [
                _cell(r["name"]),
                _cell(state),
                _cell(shift.get("horizontal_m"), 2),
                _cell(shift.get("east_m"), 2),
                _cell(shift.get("north_m"), 2),
                _cell(shift.get("vertical_m"), 2),
                _cell(shift.get("rotation_deg"), 4),
                _cell(shift.get("confidence"), 2),
                _cell(offset.get("magnitude_m"), 3),
            ]
        )
    return _table(
        "Geolocation: the shift the alignment applied, and what remains after it",
        [
            "region",
            "alignment",
            "applied horizontal shift (m)",
            "east (m)",
            "north (m)",
            "applied vertical shift (m)",
            "rotation (deg)",
            "confidence",
            "residual horizontal offset (m)",
        ],
        rows,
    )


def hazard_table(regions: list[dict[str, Any]]) -> str:
    """Slope and roughness per lander baseline, and the safe share, per region."""
    rows = []
    for r in regions:
        for b in r["hazards"]["baselines"]:
            rows.append(
                [
                    _cell(r["name"]),
                    _cell(b["baseline_m"], 1),
                    _cell(b["window_m"], 2),
                    _cell(b["slope_deg"]["median"], 1),
                    _cell(b["slope_deg"]["p95"], 1),
                    _cell(b["roughness_m"]["median"], 3),
                    _cell(b["roughness_m"]["p95"], 3),
                    _percent(r["hazards"]["fractions"]["safe"]),
                ]
            )
    return _table(
        f"Landing-site hazards (safe: slope <= {HAZARD_MAX_SLOPE_DEG:g} deg and roughness "
        f"<= {HAZARD_MAX_ROUGHNESS_M:g} m at every baseline)",
        [
            "region",
            "baseline (m)",
            "window (m)",
            "slope median (deg)",
            "slope p95 (deg)",
            "roughness median (m)",
            "roughness p95 (m)",
            "safe (%)",
        ],
        rows,
    )


def _cell(value: Any, digits: int = 3) -> str:
    if value is None:
        return "&ndash;"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return html.escape(str(value))


def _table(caption: str, header: list[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><caption>{html.escape(caption)}</caption><tr>{head}</tr>{body}</table>"


def geometry_table(regions: list[dict[str, Any]]) -> str:
    """Pair geometry per region, as the study's table."""
    rows = []
    for r in regions:
        g = r["geometry"]
        gsd = [g.get("gsd1_m"), g.get("gsd2_m")]
        rows.append(
            [
                _cell(r["name"]),
                _cell(g.get("centroid_lat"), 2),
                _cell(g.get("centroid_lon"), 2),
                _cell(None if g.get("height_m") is None else g["height_m"] / 1e3, 1),
                _cell(g.get("b_over_h")),
                _cell(g.get("convergence_deg"), 1),
                _cell(g.get("convergence_approx_deg"), 1),
                " / ".join(_cell(v, 3) for v in gsd),
                _cell(g.get("sun_elevation_min_deg"), 1),
                _cell(g.get("sun_azimuth1_deg"), 1),
                _cell(g.get("note") or g.get("geometry_source")),
            ]
        )
    return _table(
        "Pair geometry per region",
        [
            "region",
            "lat (deg)",
            "lon (deg E)",
            "H (km)",
            "B/H",
            "convergence (deg)",
            "2 arctan(B/H / 2) (deg)",
            "GSD (m)",
            "sun elevation (deg)",
            "sun azimuth (deg)",
            "geometry",
        ],
        rows,
    )


def validation_note(entry: dict[str, Any]) -> str:
    """Why a region has no figures against NAC ("" when it has them)."""
    if entry["has_nac_validation"]:
        return ""
    if entry["reference_dtm"] is None:
        return "no NAC DTM: no NAC validation"
    return "NAC DTM given, no NAC validation: see the region's warnings"


def accuracy_table(regions: list[dict[str, Any]]) -> str:
    """Vertical accuracy per region against the NAC DTM, with the void fraction flag."""
    rows = []
    for r in regions:
        n, c = r["native"] or {}, r["nac_posting"] or {}
        offset = r["horizontal_offset"] or {}
        flag = (
            f"<b>void fraction above {VOID_FRACTION_HIGH:.0%}</b>"
            if r["void_fraction_high"]
            else ""
        )
        nac = validation_note(r)
        causes = r["void_causes"]
        rows.append(
            [
                _cell(r["name"]),
                _cell(n.get("rmse")),
                _cell(n.get("std_after_bias_removal")),
                _cell(n.get("bias")),
                _cell(n.get("nmad")),
                _cell(n.get("le90")),
                _cell(c.get("rmse")),
                _cell(c.get("std_after_bias_removal")),
                _cell(offset.get("magnitude_m"), 2),
                _cell(r["void_fraction"] * 100, 1),
                _percent(causes.get("void_fraction_shadow")),
                _percent(causes.get("void_fraction_stereo")),
                "; ".join(x for x in (flag, nac) if x),
            ]
        )
    return _table(
        "Vertical accuracy per region against the NAC DTM (m)",
        [
            "region",
            "RMSE",
            "std after bias removal (the study's RMSE)",
            "bias",
            "NMAD",
            "LE90",
            "RMSE at NAC posting",
            "std after bias at NAC posting",
            "horizontal offset (m)",
            "void fraction (%)",
            "of which in shadow (%)",
            "stereo voids (%)",
            "flags",
        ],
        rows,
    )


def _percent(fraction: float | None) -> str:
    """A fraction as a percentage cell (blank when unknown)."""
    return _cell(None if fraction is None else 100 * fraction, 1)


def timing_table(regions: list[dict[str, Any]]) -> str:
    """Seconds per stage per region."""
    names = [s.name for s in STAGES if any(s.name in r["stage_seconds"] for r in regions)]
    rows = [
        [
            _cell(r["name"]),
            *(_cell(r["stage_seconds"].get(n), 1) for n in names),
            _cell(r["total_seconds"], 1),
        ]
        for r in regions
    ]
    return _table("Time per stage (s)", ["region", *names, "total"], rows)


STYLE = (
    "body{font-family:sans-serif;margin:2em;max-width:80em}table{border-collapse:collapse;"
    "margin:1em 0}td,th{border:1px solid #999;padding:.25em .5em;text-align:right}"
    "caption{font-weight:bold;text-align:left;padding:.3em 0}img{margin:.3em}"
    ".warn{color:#a40}"
)


def render_html(regions: list[dict[str, Any]]) -> str:
    """The whole page: tables, then each region's plots and warnings."""
    parts = [
        f"<!doctype html><html><head><meta charset='utf-8'><title>OHRC DEM report</title>"
        f"<style>{STYLE}</style></head><body><h1>OHRC DEM report</h1>",
        geolocation_table(regions),
        geometry_table(regions),
        accuracy_table(regions),
        hazard_table(regions),
        timing_table(regions),
        f"<p>Void fraction: share of the DEM footprint (convex hull of its valid cells) "
        f"without height; regions above {VOID_FRACTION_HIGH:.0%} are flagged. RMSE "
        "includes the bias; the standard deviation after bias removal is the figure the "
        "source study reports as RMSE.</p>",
    ]
    for r in regions:
        parts.append(f"<h2>{html.escape(r['name'])}</h2>")
        parts.extend(f"<p class='warn'>{html.escape(w)}</p>" for w in r["warnings"])
        images = [hillshade_plot(r), difference_plot(r), hazard_plot(r), *profile_plots(r)]
        parts.extend(
            f"<img alt='{html.escape(r['name'])} plot' src='data:image/png;base64,{png}'>"
            for png in images
            if png
        )
    parts.append("</body></html>")
    return "\n".join(parts)


def build_report(job_dirs: list[Path | str], out_html: Path | str) -> dict[str, Any]:
    """Write the HTML page for the job folders (one region each) and return the figures."""
    if not job_dirs:
        raise ReportError("give at least one job folder")
    regions = [region(Path(d)) for d in job_dirs]
    out_html = Path(out_html)
    with atomic_output(out_html) as stream:
        stream.write(render_html(regions).encode("utf-8"))
    return json_safe(
        {
            "html": str(out_html),
            "void_fraction_threshold": VOID_FRACTION_HIGH,
            "regions": [
                {k: v for k, v in r.items() if k not in ("profiles", "hazards")}
                | {"profiles": [{"name": p["name"], **p["figures"]} for p in r["profiles"]]}
                | {"hazards": {k: v for k, v in r["hazards"].items() if k != "codes"}}
                for r in regions
            ],
        }
    )
