"""Stage validate: how good the OHRC DEM is against the NAC DTM, in the figures a paper shows.

Inputs: the aligned, bias-corrected DEM (``75-offset/dem.tif``), the grid stage's mean
triangulation error per cell (``60-grid/error.tif``), the fill stage's source fractions, and
the spec's ``reference_dtm`` (NAC DTM, any lunar CRS) and ``transects``. Outputs in
``95-validate/``: ``figures.json`` (also the stage's figures), ``difference.tif`` (OHRC minus
NAC on the OHRC grid, float32 COG), ``profiles.json`` and ``profiles.csv``.

Figures (metres; ``d`` = OHRC minus NAC over the cells both hold):

- ``native``: the NAC resampled bilinearly onto the OHRC grid; ``nac_posting``: the OHRC
  DEM averaged (``Resampling.average``: the mean of the OHRC cells each NAC cell holds, any
  number of them) onto the NAC's own grid, against the NAC's own values. Each holds
  ``bias`` (mean d), ``median``, ``rmse`` (sqrt mean d^2, bias included),
  ``std_after_bias_removal`` (population std of d: the RMSE once the bias is removed; the
  source study reports this figure as its "RMSE"), ``nmad`` (1.4826 median |d - median d|),
  ``le90`` (90th percentile of |d|), ``le90_after_bias_removal`` (of |d - mean d|),
  ``count``, and ``void_fraction``.
- ``void_fraction``: the share of the DEM's footprint (the convex hull of its valid cells)
  without an OHRC height; ``void_fraction_grid`` over the whole grid. At the NAC posting a
  NAC cell is void when none of the OHRC cells it holds has a height. ``void_fraction_high``
  flags more than ``VOID_FRACTION_HIGH``.
- ``void_causes`` (in a job): ``void_fraction`` split into ``void_fraction_shadow`` and
  ``void_fraction_stereo`` (occlusion, matching failures) by the share of the grid stage's
  voids that lie in the left image's cast shadows (``grid``: pipeline.stages.voids).
- ``triangulation_error``: mean and population std (m) of the per-cell mean triangulation
  error (closest approach of the two rays).
- ``horizontal_offset``: the shift (east, north metres of the DEM's map frame) that moves
  NAC relief onto OHRC relief. Hillshades (pipeline.coreg.coarse_search.shade) on a grid of the NAC
  posting (at least ``OFFSET_DEM_POSTINGS`` DEM postings) in the DEM's CRS (OHRC averaged,
  NAC bilinear), each times a Hanning window and a taper of their common valid mask, are
  correlated through their cross-power spectrum, whose peak is
  refined to 1/``UPSAMPLE`` cell by a matrix DFT; the NAC is then resampled at the shift
  found and correlated again until the step is below ``CONVERGED_CELLS`` (a fixed window
  biases one correlation towards zero shift; at convergence the bias vanishes). The
  spectrum is not normalised to its phase: on windowed hillshades with voids pure phase
  correlation (OpenCV's phaseCorrelate) erred by up to 0.9 m at a 2 m posting where this
  errs by 0.16 m. ``confidence`` is the correlation coefficient at the peak, ``confident``
  when at least ``MIN_OFFSET_NCC`` and converged.
- ``profiles``: along the spec's transects (GeoJSON lines, lon/lat 0..360 east) or, when
  absent, two lines through the DEM's centre across its relief (pipeline.geometry.profile), sampled
  every DEM posting: the same statistics per line.

Memory (docs/architecture.md, Tiles): the DEM, the NAC resampled onto it and the
difference are handled by bands of rows (``pipeline.formats.raster.band_grids``), the
difference written band by band (``CogWriter``), so memory does not grow with the DEM.
``count``, ``bias``, ``rmse``, ``std_after_bias_removal``, the triangulation error's mean
and std, and the void fractions are exact (sums over the bands); ``median``, ``nmad``,
``le90``, ``le90_after_bias_removal`` and the triangulation error's median are taken on a
bounded deterministic sample (every k-th finite value in row-major order, at most
``pipeline.geometry.stats.SAMPLE_VALUES``: exact on any DEM with no more cells than that).
The footprint is the convex hull of every row's first and last valid cell, gathered by
bands (``pipeline.formats.raster.Footprint``). The automatic transects are chosen on the
DEM averaged onto at most ``FIT_CELLS`` cells, and the horizontal offset is correlated on
at most ``OFFSET_CELLS`` cells (a coarser posting for a larger DEM); the void causes work
by bands likewise (pipeline.stages.voids).

Warnings (``warnings``, never silent): no reference DTM (the validation against NAC is
skipped; triangulation error and void fractions are still given), a NAC that does not
overlap the DEM, one mostly void over it (more than ``MOSTLY_VOID`` of the DEM's cells
without a NAC height), a low-confidence horizontal offset, a transect that misses the DEM.
A reference DTM in another body's CRS is an error (pipeline.formats.dtm.DtmError).

Against CNES demcompare (0.6; tests/pipeline/test_validate.py runs it on the same pair):
its ``alti-diff`` is reference minus secondary, so with the NAC as reference its mean and
median are ours negated; rmse, std (population, ddof 0) and nmad (factor 1.4826) are
defined as ours; its ``percentil_90`` is the 90th percentile of |d - mean d|, our
``le90_after_bias_removal``, not our ``le90``; its statistics module rounds every figure
to 5 decimals and computes in float32 (the DEMs' type), ours in float64; with
``sampling_source: sec`` it resamples the reference bilinearly onto the secondary's grid
(GDAL, float32) cropped to the common bounds, as our native figures do (in float64), while
at the NAC posting we average the OHRC DEM where demcompare (``sampling_source: ref``)
would interpolate it bilinearly. On a pair sharing one grid the figures agree to 1e-6
relative; where demcompare resamples a NAC of -1500 m heights itself, its float32 rounding
(1e-4 m) moves the median by 1e-4 and the NMAD by 4e-4 relative.
"""

from __future__ import annotations

import csv
import io
import logging
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import rasterio
from affine import Affine
from rasterio.transform import array_bounds
from rasterio.warp import Resampling, reproject, transform_bounds
from rasterio.windows import Window, from_bounds
from scipy.ndimage import gaussian_filter

from pipeline.coreg.coarse_search import shade
from pipeline.coreg.steps import lattice_grid
from pipeline.fileio import atomic_output, write_json
from pipeline.formats import raster
from pipeline.formats.raster import (
    NODATA,
    CogWriter,
    Footprint,
    Grid,
    band_grids,
    dem_bands,
    dem_values,
    read_dem,
    read_dem_rows,
    resample_onto,
)
from pipeline.geometry.profile import (
    ProfileError,
    compare_along,
    relief_transects,
    transect_vertices,
)
from pipeline.geometry.stats import Summary
from pipeline.stage import StageContext, read_done
from pipeline.stages.dems import FIT_CELLS, reference_of
from pipeline.stages.voids import split, void_causes

log = logging.getLogger("ohrc.pipeline")

VOID_FRACTION_HIGH = 0.20
"""A DEM whose footprint is more than this share void is flagged (``void_fraction_high``)."""
MOSTLY_VOID = 0.5
"""A NAC DTM without height at more than this share of the DEM's valid cells is warned of."""
MIN_OFFSET_NCC = 0.6
"""Least correlation coefficient of the hillshades at the offset found to call it confident
(matching synthetic relief gives 0.94 to 0.99 with 0.15 to 0.4 m of noise, unrelated relief
0.3 to 0.5)."""
MIN_OFFSET_CELLS = 256
"""Least number of common valid cells on the coarse grid to correlate."""
OFFSET_DEM_POSTINGS = 4
"""The offset is correlated at the NAC posting, but never finer than this many DEM postings
(single OHRC cells are noise-dominated: at 0.5 m with 0.15 m of noise the hillshades
correlated at 0.47)."""
UPSAMPLE = 50
"""The correlation peak is located to 1/UPSAMPLE of a coarse cell."""
MAX_ITERATIONS = 5
CONVERGED_CELLS = 0.02
"""The horizontal offset is re-estimated at the shift found until the step is this small."""
OFFSET_CELLS = 4_000_000
"""Most cells of the grid the horizontal offset is correlated on: a larger DEM is
correlated at a coarser posting, so that memory does not grow with it."""

DEFINITIONS = {
    "difference": "OHRC DEM minus NAC DTM (m), over the cells both hold",
    "rmse": "sqrt(mean(d^2)), the bias included",
    "std_after_bias_removal": "population standard deviation of d, the RMSE after removing "
    "the bias; the source study reports this figure as its RMSE",
    "nmad": "1.4826 * median(|d - median(d)|)",
    "le90": "90th percentile of |d|",
    "le90_after_bias_removal": "90th percentile of |d - mean(d)| (demcompare's percentil_90)",
    "void_fraction": "share of the DEM footprint (convex hull of its valid cells) without an "
    "OHRC height",
    "horizontal_offset": "shift (east, north m) moving NAC relief onto OHRC relief",
}


def accuracy(differences: Summary) -> dict[str, Any]:
    """The module's labelled statistics of elevation differences gathered band by band
    (pipeline.geometry.stats.Summary: the mean-based figures exact, the median-based ones
    and ``le90_after_bias_removal`` on its bounded sample)."""
    stats = differences.stats()
    stats["std_after_bias_removal"] = stats.pop("std")
    sample = differences.sample()
    stats["le90_after_bias_removal"] = (
        float(np.percentile(np.abs(sample - stats["bias"]), 90)) if sample.size else math.nan
    )
    return stats


def cells_of(grid: Grid) -> int:
    """The number of cells of a grid."""
    return grid.shape[0] * grid.shape[1]


def dem_footprint(dem: Path) -> Footprint:
    """The footprint (convex hull of the valid cells) of a DEM file, read band by band."""
    footprint = Footprint()
    for row, _, heights in dem_bands(dem):
        footprint.add(row, np.isfinite(heights))
    return footprint


def void_figures(dem: Path, footprint: Footprint) -> dict[str, Any]:
    """Void fractions of a DEM file over its footprint and over its whole grid, counted
    band by band."""
    valid = inside = valid_inside = cells = 0
    for row, _, heights in dem_bands(dem):
        finite = np.isfinite(heights)
        mask = footprint.mask(row, finite)
        valid, cells = valid + int(finite.sum()), cells + finite.size
        inside, valid_inside = inside + int(mask.sum()), valid_inside + int((finite & mask).sum())
    fraction = 1.0 - valid_inside / inside if inside else 1.0
    return {
        "void_fraction": fraction,
        "void_fraction_grid": 1.0 - valid / cells,
        "footprint_cells": inside,
        "void_fraction_high": bool(fraction > VOID_FRACTION_HIGH),
    }


def triangulation_error(path: Path | None) -> dict[str, Any]:
    """Mean and population std (m) of a per-cell triangulation error raster, exact by
    bands, and its median on a bounded sample (pipeline.geometry.stats.Summary)."""
    if path is None or not Path(path).is_file():
        return {"note": "no triangulation error raster"}
    values = Summary(cells_of(Grid.of(path)))
    for _, _, error in dem_bands(path):
        values.add(error)
    if values.count == 0:
        return {"cells": 0, "mean_m": None, "std_m": None, "median_m": None}
    stats = values.stats()
    return {
        "cells": values.count,
        "mean_m": stats["bias"],
        "std_m": stats["std"],
        "median_m": stats["median"],
    }


def reference_window_grid(reference: Path, grid: Grid) -> Grid | None:
    """The reference DTM's own grid cropped to the bounds of ``grid`` (None if disjoint)."""
    with rasterio.open(reference) as src:
        bounds = transform_bounds(
            grid.crs, src.crs, *array_bounds(*grid.shape, grid.transform), densify_pts=21
        )
        window = from_bounds(*bounds, transform=src.transform)
        col0, row0 = max(int(np.floor(window.col_off)), 0), max(int(np.floor(window.row_off)), 0)
        col1 = min(int(np.ceil(window.col_off + window.width)), src.width)
        row1 = min(int(np.ceil(window.row_off + window.height)), src.height)
        if col1 <= col0 or row1 <= row0:
            return None
        window = Window(col0, row0, col1 - col0, row1 - row0)
        return Grid(src.window_transform(window), (row1 - row0, col1 - col0), src.crs.to_wkt())


def at_nac_posting(dem: Path, reference: Path, grid: Grid, footprint: Footprint) -> dict[str, Any]:
    """Statistics with the DEM averaged onto the reference's own grid, and the void
    fraction there (NAC cells inside the DEM's footprint that no OHRC cell reaches), by
    bands of the reference's grid holding about ``BAND_CELLS`` DEM cells each."""
    coarse = reference_window_grid(reference, grid)
    if coarse is None:
        return accuracy(Summary()) | {"void_fraction": None}
    differences, void, inside_cells = Summary(cells_of(coarse)), 0, 0
    ratio = (coarse.posting_m / grid.posting_m) ** 2
    for _, band in band_grids(coarse, int(raster.BAND_CELLS / max(ratio, 1.0))):
        averaged = resample_onto(dem, band, Resampling.average)
        nac = resample_onto(reference, band, Resampling.nearest)  # same grid: its own values
        inside = _footprint_onto(dem, grid, footprint, band)
        differences.add(averaged - nac)
        void += int((~np.isfinite(averaged) & inside).sum())
        inside_cells += int(inside.sum())
    figures = accuracy(differences)
    figures["posting_m"] = coarse.posting_m
    figures["void_fraction"] = void / inside_cells if inside_cells else None
    return figures


def _footprint_onto(dem: Path, grid: Grid, footprint: Footprint, other: Grid) -> np.ndarray:
    """The footprint of the DEM on ``grid`` moved onto another grid: the cells at least
    half inside it (average resampling of the footprint's rows that reach ``other``, two
    rows of margin)."""
    share = np.zeros(other.shape, np.float32)
    west, south, east, north = transform_bounds(
        other.crs, grid.crs, *array_bounds(*other.shape, other.transform), densify_pts=21
    )
    top, bottom = ((~grid.transform) @ (west, y) for y in (north, south))
    row0 = max(int(np.floor(min(top[1], bottom[1]))) - 2, 0)
    row1 = min(int(np.ceil(max(top[1], bottom[1]))) + 2, grid.shape[0])
    if row1 <= row0:
        return share >= 0.5
    mask = footprint.mask(row0, np.isfinite(read_dem_rows(dem, row0, row1 - row0)))
    reproject(
        mask.astype(np.float32),
        share,
        src_transform=grid.transform @ Affine.translation(0, row0),
        src_crs=grid.crs,
        dst_transform=other.transform,
        dst_crs=other.crs,
        resampling=Resampling.average,
    )
    return share >= 0.5


def correlation_shift(
    a: np.ndarray, b: np.ndarray, factor: int = UPSAMPLE
) -> tuple[float, float, float]:
    """(rows, cols, ncc): the sub-cell shift of ``b``'s content relative to ``a``'s
    (b(p) ~ a(p - shift)) at the peak of their cross-power spectrum's inverse, refined on a
    lattice of 1/``factor`` cell over +-0.75 cell by a matrix DFT; ``ncc`` the correlation
    coefficient there. Both arrays hold zero-mean, windowed values (no NaN)."""
    rows, cols = a.shape
    cross = np.fft.fft2(b) * np.conj(np.fft.fft2(a))
    correlation = np.fft.ifft2(cross).real
    i, j = np.unravel_index(np.argmax(correlation), correlation.shape)
    i, j = (i - rows if i > rows // 2 else i), (j - cols if j > cols // 2 else j)
    steps = np.arange(int(1.5 * factor) + 1) / factor - 0.75
    r, c = i + steps, j + steps
    kernel_r = np.exp(2j * np.pi * np.outer(r, np.fft.fftfreq(rows)))
    kernel_c = np.exp(2j * np.pi * np.outer(np.fft.fftfreq(cols), c))
    fine = (kernel_r @ cross @ kernel_c).real / (rows * cols)
    p, q = np.unravel_index(np.argmax(fine), fine.shape)
    ncc = fine[p, q] / np.sqrt((a * a).sum() * (b * b).sum())
    return float(r[p]), float(c[q]), float(ncc)


def horizontal_offset(dem: Path, reference: Path, grid: Grid, posting_m: float) -> dict[str, Any]:
    """The shift (m) moving NAC relief onto OHRC relief (module docstring): hillshades on a
    grid of ``posting_m`` in the DEM's CRS, correlated, the NAC resampled at the shift found
    so far and correlated again until the step is below ``CONVERGED_CELLS``."""
    coarse = lattice_grid(grid, array_bounds(*grid.shape, grid.transform), posting_m)
    ohrc = shade(resample_onto(dem, coarse, Resampling.average), posting_m)
    hanning = cv2.createHanningWindow((coarse.shape[1], coarse.shape[0]), cv2.CV_64F)
    east = north = 0.0
    for iteration in range(1, MAX_ITERATIONS + 1):  # noqa: B007 (reported after the loop)
        moved = Grid(Affine.translation(-east, -north) @ coarse.transform, coarse.shape, coarse.crs)
        nac = shade(resample_onto(reference, moved), posting_m)
        both = np.isfinite(ohrc) & np.isfinite(nac)
        if both.sum() < MIN_OFFSET_CELLS or min(coarse.shape) < 8:
            return {
                "note": f"only {int(both.sum())} common cells at {posting_m:.2f} m: too "
                "few to correlate",
                "confident": False,
            }
        window = hanning * gaussian_filter(both.astype(np.float64), 2.0) * both
        a, b = (np.where(both, image - image[both].mean(), 0.0) * window for image in (nac, ohrc))
        d_row, d_col, ncc = correlation_shift(a, b)
        east, north = east + d_col * posting_m, north - d_row * posting_m  # rows run south
        if math.hypot(d_row, d_col) < CONVERGED_CELLS:
            break
    converged = math.hypot(d_row, d_col) < CONVERGED_CELLS
    return {
        "east_m": east,
        "north_m": north,
        "magnitude_m": math.hypot(east, north),
        "posting_m": posting_m,
        "confidence": ncc,
        "iterations": iteration,
        "converged": converged,
        "confident": bool(converged and ncc >= MIN_OFFSET_NCC),
        "cells": int(both.sum()),
    }


def profiles(
    dem: Path, reference: Path, grid: Grid, transects: object | None
) -> tuple[list[dict[str, Any]], list[str]]:
    """The profiles along the spec's transects (or two across the relief, chosen on the
    DEM averaged onto at most ``FIT_CELLS`` cells), and warnings."""
    out, warnings = [], []
    if transects:
        lines, source = transect_vertices(transects, grid.crs), "spec"
    else:
        heights, coarse = read_dem(dem, FIT_CELLS)
        try:
            lines = [
                (f"relief{k}", vertices)
                for k, vertices in enumerate(relief_transects(heights, coarse.transform), 1)
            ]
        except ProfileError as exc:
            return [], [f"no automatic transect: {exc}"]
        source = "auto"
    for name, vertices in lines:
        try:
            profile = compare_along(dem, reference, vertices, grid.posting_m, grid.crs)
        except ProfileError as exc:
            warnings.append(f"transect {name}: {exc}")
            continue
        figures = profile.figures()
        figures["std_after_bias_removal"] = figures.pop("std")
        out.append(
            {
                "name": name,
                "source": source,
                "vertices_m": vertices.tolist(),
                "figures": figures,
                "rows": profile.rows(),
            }
        )
    return out, warnings


def write_profiles(entries: list[dict[str, Any]], out: Path) -> None:
    """``profiles.json`` (every line with its figures and samples) and ``profiles.csv``."""
    write_json(json_safe(entries), out / "profiles.json")
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(["transect", "distance_m", "x_m", "y_m", "ohrc_m", "nac_m", "difference_m"])
    for entry in entries:
        for row in entry["rows"]:
            writer.writerow(
                [
                    entry["name"],
                    *(
                        ("" if row[k] is None else f"{row[k]:.4f}")
                        for k in ("distance_m", "x", "y", "dem_m", "reference_m", "difference_m")
                    ),
                ]
            )
    with atomic_output(out / "profiles.csv") as stream:
        stream.write(text.getvalue().encode("utf-8"))


def json_safe(value: Any) -> Any:
    """A JSON-able copy: NaN and infinities as None, numpy scalars as Python numbers."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def coverage(
    valid: int, overlap: int, reference: Path, grid: Grid
) -> tuple[dict[str, Any], list[str]]:
    """How much of the DEM the reference covers (``valid`` DEM cells, ``overlap`` of them
    with a NAC height), and the warnings that calls for."""
    nac_void = 1.0 - overlap / valid if valid else 1.0
    figures = {
        "reference_dtm": str(reference),
        "overlap_cells": overlap,
        "nac_void_over_dem": nac_void,
    }
    if not overlap:
        disjoint = reference_window_grid(reference, grid) is None
        reason = "does not overlap the DEM" if disjoint else "has no height over the DEM"
        return figures, [f"the reference DTM {reference} {reason}: no validation against NAC"]
    if nac_void > MOSTLY_VOID:
        return figures, [
            f"the reference DTM is mostly void over the DEM: {nac_void:.0%} of the "
            "DEM's cells have no NAC height; the figures rest on the rest"
        ]
    return figures, []


def native_difference(dem: Path, reference: Path, path: Path) -> tuple[Summary, int]:
    """OHRC minus NAC (bilinear onto the DEM's grid), band by band: written to ``path``
    (float32 COG) and summed up; with the number of valid DEM cells."""
    grid = Grid.of(dem)
    differences, valid = Summary(cells_of(grid)), 0
    with CogWriter(path, grid.shape, "float32", grid.transform, grid.crs, NODATA) as writer:
        for row, band, heights in dem_bands(dem):
            difference = heights - resample_onto(reference, band)
            writer.write(row, dem_values(difference))
            differences.add(difference)
            valid += int(np.isfinite(heights).sum())
    return differences, valid


def compare(
    dem: Path, reference: Path, out: Path, footprint: Footprint, transects: object | None
) -> tuple[dict[str, Any], list[str]]:
    """The figures against the reference DTM (``native``, ``nac_posting``,
    ``horizontal_offset``, ``profiles``) and the warnings; writes difference.tif and the
    profile files into ``out`` when the reference overlaps the DEM (its footprint
    ``footprint``)."""
    grid = Grid.of(dem)
    differences, valid = native_difference(dem, reference, out / "difference.tif")
    figures, warnings = coverage(valid, differences.count, reference, grid)
    if not figures["overlap_cells"]:
        (out / "difference.tif").unlink()
        return figures, warnings
    figures["native"] = accuracy(differences) | {"posting_m": grid.posting_m}
    figures["nac_posting"] = at_nac_posting(dem, reference, grid, footprint)
    with rasterio.open(reference) as src:
        nac_posting = float(abs(src.transform.a))
    bounded = grid.posting_m * math.sqrt(cells_of(grid) / OFFSET_CELLS)
    offset = horizontal_offset(
        dem, reference, grid, max(nac_posting, OFFSET_DEM_POSTINGS * grid.posting_m, bounded)
    )
    if not offset.get("confident"):
        detail = offset.get("note") or f"correlation {offset['confidence']:.2f}"
        warnings.append(f"the horizontal offset is not confident ({detail})")
    figures["horizontal_offset"] = offset
    lines, line_warnings = profiles(dem, reference, grid, transects)
    write_profiles(lines, out)
    figures["profiles"] = [{k: v for k, v in line.items() if k != "rows"} for line in lines]
    return figures, warnings + line_warnings


def validate(
    dem: Path,
    reference: Path | None,
    out: Path,
    error: Path | None = None,
    transects: object | None = None,
    filled: dict[str, Any] | None = None,
    voids: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """All the figures of the module docstring for one DEM (``voids``: the void causes of
    pipeline.stages.voids, reported as given); writes ``out/figures.json``."""
    footprint = dem_footprint(dem)
    figures: dict[str, Any] = {
        "dem": str(dem),
        "posting_m": Grid.of(dem).posting_m,
        **void_figures(dem, footprint),
        "triangulation_error": triangulation_error(error),
        "definitions": DEFINITIONS,
    }
    if voids is not None:
        figures["void_causes"] = {"grid": voids, **split(figures["void_fraction"], voids)}
    if filled is not None:
        figures["filled"] = {
            k: filled[k] for k in ("ohrc_fraction", "nac_fraction", "empty_fraction") if k in filled
        }
    if reference is None:
        figures["reference_dtm"] = None
        warnings = [
            "no reference_dtm: the validation against NAC is skipped (void fraction "
            "and triangulation error only)"
        ]
    else:
        compared, warnings = compare(dem, reference, out, footprint, transects)
        figures.update(compared)
    if figures["void_fraction_high"]:
        warnings.append(
            f"the DEM's footprint is {figures['void_fraction']:.0%} void (more than "
            f"{VOID_FRACTION_HIGH:.0%})"
        )
    for warning in warnings:
        log.warning("validate: %s", warning)
    figures["warnings"] = warnings
    figures = json_safe(figures)
    write_json(figures, out / "figures.json")
    return figures


def run(context: StageContext) -> dict[str, Any]:
    """The validate stage (module docstring)."""
    done = read_done(context.inputs["fill"]) or {}
    inputs = context.inputs
    causes = (
        void_causes(inputs["grid"], inputs["crop"], inputs["bundle"], context.spec)
        if {"crop", "bundle"} <= set(inputs)
        else None
    )
    return validate(
        inputs["offset"] / "dem.tif",
        reference_of(context.spec),
        context.out,
        error=inputs["grid"] / "error.tif",
        transects=context.spec["transects"],
        filled=done.get("figures"),
        voids=causes,
    )
