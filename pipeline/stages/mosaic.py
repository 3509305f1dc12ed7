"""Priority-blended mosaics of DEMs (and a NAC DTM beneath them), and the mosaic stage.

Weights (the shape of ASP's ``dem_mosaic --priority-blending-length``): each input is
reprojected (bilinear) onto the mosaic grid; its weight at a valid cell is
``min(1, d / blend_px)``, ``d`` the Euclidean distance in cells from that cell's centre to
the nearest void cell centre of the same input on the grid
(``scipy.ndimage.distance_transform_edt``), 0 on voids. The mosaic grid's own border is not
an edge (an input may continue beyond it); an input without voids weighs 1 everywhere.

Priorities: the inputs are composited from the lowest priority up, each over what lies
beneath it (alpha compositing): ``A' = w + (1 - w) A`` and
``V' = (w z + (1 - w) A V) / A'``, with ``V``, ``A`` the height and coverage below. So
where an input's weight is 1 it alone gives the height, in its edge ramp it blends over the
lower ones, and where nothing lies beneath it its own height stands at any weight. The NAC
DTM, when given, is the lowest priority; it never extends the mosaic grid.

Seams: for each input over what lies beneath it, the blending zone is crossed by the
4-neighbour cell pairs where its weight differs and both cells have a height beneath. The
step of a pair is the change of the departure of the new composite from the one beneath,
``|(V'_p - V_p) - (V'_q - V_q)|`` (metres): terrain common to both sides cancels, a hard
seam shows its full jump. The criterion of a good seam: the mean step across the zone is
at most twice the NMAD of (input - beneath) over their overlap.

Grid: a given grid, or that of the highest-priority DEM (its CRS, its posting or a given
one, its cell lattice) extended over the union of all DEMs' bounds. Every input must be in
a lunar map projection (pipeline.formats.dtm refuses another body's CRS with the reason).

Memory (docs/architecture.md, Tiles): the mosaic is built by bands of rows of about
``BAND_CELLS`` / (number of inputs) cells, each input reprojected onto the band grown by
``ceil(blend_px)`` rows on either side (a cell's weight depends only on voids nearer than
``blend_px`` cells, so the band's weights are those of the whole grid) and by the row above
it (the vertical cell pairs across the band's top edge), and written band by band
(``CogWriter``). Every raster and count is exact; of the seam figures, ``nmad_m`` is taken
on a bounded deterministic sample of the differences (pipeline.geometry.stats.Summary:
exact up to ``SAMPLE_VALUES`` overlap cells), the others are exact sums.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from affine import Affine
from rasterio.transform import array_bounds
from rasterio.warp import transform_bounds
from scipy.ndimage import distance_transform_edt

from pipeline.coreg.steps import lattice_grid
from pipeline.errors import OhrcError
from pipeline.formats import raster
from pipeline.formats.dtm import read_dtm_info
from pipeline.formats.raster import (
    NODATA,
    CogWriter,
    Grid,
    band_grids,
    dem_bands,
    dem_values,
    resample_onto,
)
from pipeline.geometry.stats import Summary, nmad
from pipeline.parameters import Parameter
from pipeline.stage import StageContext
from pipeline.stages.dems import pass_through, reference_of

BLEND_PX = 14
"""Default blending length (cells), as ASP's dem_mosaic priority blending."""
PARAMETERS = (
    Parameter(
        "blend_px",
        "integer",
        BLEND_PX,
        "blending length: each DEM's weight falls "
        "from 1 to 0 over this many cells from its valid edge",
        unit="cells",
        minimum=1,
        maximum=1000,
    ),
)
SEAM_NMAD_FACTOR = 2.0
"""A seam is good when its mean step is at most this many NMADs of the difference."""


class MosaicError(OhrcError):
    """Mosaic inputs that cannot be combined: none given, unreadable, another body's CRS."""


@dataclass(frozen=True)
class Layer:
    """One input on the mosaic grid: its name, priority, heights (m, NaN = void)."""

    name: str
    priority: float
    heights: np.ndarray


@dataclass(frozen=True)
class Blend:
    """A blended mosaic: heights (NaN where nothing covers), each layer's share of the
    final height (priority order, each 0..1, summing to 1 where covered), seam figures."""

    heights: np.ndarray
    contributions: list[np.ndarray]
    seams: list[dict[str, Any]]


def edge_weights(valid: np.ndarray, blend_px: float) -> np.ndarray:
    """``min(1, d / blend_px)`` at valid cells, ``d`` the distance (cells) to the nearest
    void cell; 0 on voids; 1 everywhere without voids (module docstring)."""
    valid = np.asarray(valid, dtype=bool)
    if blend_px <= 0 or valid.all():
        return valid.astype(np.float64)
    return np.minimum(distance_transform_edt(valid) / float(blend_px), 1.0)


class Seam:
    """The seam figures of one input over the composite beneath it (module docstring),
    gathered band by band: the differences input - beneath over their overlap, and the
    steps of the cell pairs across the blending zone."""

    def __init__(self, name: str, priority: float, cells: int) -> None:
        """``cells``: the mosaic grid's cells (bounds the sample of the differences)."""
        self.name, self.priority = name, priority
        self.differences, self.steps = Summary(cells), Summary(2 * cells)
        self.beneath = False

    def add(
        self,
        heights: np.ndarray,
        weight: np.ndarray,
        below: np.ndarray,
        new: np.ndarray,
        context: int,
    ) -> None:
        """Add a band of rows (m; ``new`` the composite with this input over ``below``)
        whose first ``context`` rows (0 or 1) belong to the band above: they count only
        for the vertical pairs that cross into this band."""
        if not np.isfinite(below).any():
            return
        self.beneath = self.beneath or bool(np.isfinite(below[context:]).any())
        self.differences.add(heights[context:] - below[context:])
        departure = new - below
        zones = []
        for a, b in ((np.s_[:-1, :], np.s_[1:, :]), (np.s_[context:, :-1], np.s_[context:, 1:])):
            across = (weight[a] != weight[b]) & np.isfinite(below[a]) & np.isfinite(below[b])
            zones.append(np.abs(departure[a] - departure[b])[across])
        self.steps.add(np.concatenate(zones))

    def figures(self) -> dict[str, Any]:
        """Overlap cells, NMAD of the difference, pairs across the zone, mean and max
        step (m), bias (m), and whether the seam is good."""
        out: dict[str, Any] = {
            "input": self.name,
            "priority": self.priority,
            "overlap_cells": self.differences.count,
            "zone_pairs": self.steps.count,
        }
        if self.steps.count == 0 or self.differences.count == 0:
            out["note"] = "no overlap with the inputs beneath: no seam"
            return out
        spread = nmad(self.differences.sample())
        steps = self.steps.stats()
        out.update(
            nmad_m=spread,
            mean_step_m=steps["bias"],
            max_step_m=steps["max"],
            bias_m=self.differences.stats()["bias"],
            step_to_nmad=steps["bias"] / spread if spread > 0 else None,
            ok=bool(steps["bias"] <= SEAM_NMAD_FACTOR * spread),
        )
        return out


def composite(
    heights: list[np.ndarray], weights: list[np.ndarray], seams: list[Seam], context: int = 0
) -> np.ndarray:
    """Composite layers' heights (highest priority first, m, NaN = void) with their
    weights from the lowest up (module docstring), adding each one's seam (``Seam.add``);
    the composite heights."""
    below = np.full(heights[0].shape, np.nan)
    coverage = np.zeros(below.shape)
    for layer, weight, seam in zip(reversed(heights), reversed(weights), reversed(seams)):
        z = np.nan_to_num(layer)
        new_coverage = weight + (1.0 - weight) * coverage
        with np.errstate(invalid="ignore", divide="ignore"):
            new = (weight * z + (1.0 - weight) * coverage * np.nan_to_num(below)) / new_coverage
        new[new_coverage <= 0] = np.nan
        seam.add(layer, weight, below, new, context)
        below, coverage = new, new_coverage
    return below


def blend(layers: list[Layer], blend_px: float = BLEND_PX) -> Blend:
    """Composite layers in memory (highest priority first) from the lowest up (module
    docstring)."""
    if not layers:
        raise MosaicError("a mosaic needs at least one DEM")
    weights = [edge_weights(np.isfinite(layer.heights), blend_px) for layer in layers]
    seams = [Seam(layer.name, layer.priority, layer.heights.size) for layer in layers]
    heights = composite([layer.heights for layer in layers], weights, seams)
    return Blend(heights, _contributions(weights), [s.figures() for s in seams if s.beneath])


def _contributions(weights: list[np.ndarray]) -> list[np.ndarray]:
    """Each layer's share of the final height: ``w_i * prod(1 - w_j, j above i)``,
    normalised by the total coverage."""
    remaining = np.ones(weights[0].shape)
    shares = []
    for weight in weights:
        shares.append(weight * remaining)
        remaining = remaining * (1.0 - weight)
    total = 1.0 - remaining
    with np.errstate(invalid="ignore", divide="ignore"):
        return [np.where(total > 0, share / total, 0.0) for share in shares]


def mosaic_grid(paths: list[Path], posting_m: float | None = None) -> Grid:
    """The grid of the first DEM extended over the union of all the DEMs' bounds (each
    transformed into the first one's CRS), on the first DEM's cell lattice, at its posting
    or at ``posting_m`` (metres)."""
    first = Grid.of(paths[0])
    west, south, east, north = np.inf, np.inf, -np.inf, -np.inf
    for path in paths:
        grid = Grid.of(path)
        bounds = transform_bounds(
            grid.crs, first.crs, *array_bounds(*grid.shape, grid.transform), densify_pts=21
        )
        west, south = min(west, bounds[0]), min(south, bounds[1])
        east, north = max(east, bounds[2]), max(north, bounds[3])
    return lattice_grid(first, (west, south, east, north), posting_m or first.posting_m)


def ordered_inputs(
    inputs: list[tuple[Path, float]], nac: Path | None
) -> list[tuple[str, float, Path]]:
    """(name, priority, path) of the inputs, highest priority first (ties keep their
    order), and of the NAC beneath them."""
    ordered = sorted(enumerate(inputs), key=lambda item: (-item[1][1], item[0]))
    layers = [(str(path), float(priority), path) for _, (path, priority) in ordered]
    if nac is not None:
        lowest = min(float(priority) for _, priority in inputs) - 1.0
        layers.append((str(nac), lowest, nac))
    return layers


def mosaic_bands(grid: Grid, layers: int) -> Iterator[tuple[int, Grid]]:
    """The bands of rows a mosaic of ``layers`` inputs is built by: about ``BAND_CELLS`` /
    ``layers`` cells each (``band_grids``)."""
    return band_grids(grid, raster.BAND_CELLS // layers)


def window_cells(grid: Grid, layers: int, blend_px: float) -> int:
    """The most cells of one input that a band of the mosaic on ``grid`` holds at once:
    its rows, the row above and ``ceil(blend_px)`` rows on either side (``band_layers``)."""
    _, band = next(mosaic_bands(grid, layers))
    return min(band.shape[0] + 1 + 2 * math.ceil(blend_px), grid.shape[0]) * grid.shape[1]


def band_layers(
    paths: list[Path], grid: Grid, row: int, rows: int, blend_px: float
) -> tuple[list[np.ndarray], list[np.ndarray], int]:
    """The inputs' heights (m, NaN = void) and weights on rows ``row`` .. ``row + rows`` of
    ``grid`` and the row above them, each input reprojected onto those rows grown by
    ``ceil(blend_px)`` rows either side (module docstring); with the number of rows above
    (0 for the first band, else 1)."""
    halo = math.ceil(blend_px)
    start = max(row - 1, 0)
    top, bottom = max(start - halo, 0), min(row + rows + halo, grid.shape[0])
    window = Grid(
        grid.transform @ Affine.translation(0, top), (bottom - top, grid.shape[1]), grid.crs
    )
    keep = np.s_[start - top : row + rows - top]
    heights = [resample_onto(path, window) for path in paths]
    weights = [edge_weights(np.isfinite(h), blend_px)[keep] for h in heights]
    return [h[keep] for h in heights], weights, row - start


def _check_lunar(path: Path) -> None:
    """Raise MosaicError for a missing file, DtmError for a non-lunar or unreadable one."""
    if not Path(path).is_file():
        raise MosaicError(f"{path}: no such DEM file")
    read_dtm_info(path)


def mosaic(
    inputs: Sequence[tuple[Path | str, float]],
    out_path: Path | str,
    blend_px: float = BLEND_PX,
    grid: Grid | None = None,
    nac: Path | str | None = None,
    posting_m: float | None = None,
) -> dict[str, Any]:
    """Mosaic DEMs given as (path, priority) (higher priority on top) over an optional NAC
    DTM into ``out_path`` (float32 COG) on ``grid``, by default ``mosaic_grid`` of the DEMs
    at ``posting_m`` (None: the first DEM's), with ``<stem>_source.tif`` (uint8: the 1-based
    index, in priority order with the NAC last, of the input giving most of each cell's
    height; 0 empty) and ``<stem>_weight.tif`` (float32: the top input's share of each
    cell's height) beside it, band by band (module docstring). Returns the figures."""
    if not inputs:
        raise MosaicError("a mosaic needs at least one DEM")
    dems = [(Path(path), priority) for path, priority in inputs]
    for path in [path for path, _ in dems] + ([Path(nac)] if nac else []):
        _check_lunar(path)
    grid = grid or mosaic_grid([path for path, _ in dems], posting_m)
    layers = ordered_inputs(dems, Path(nac) if nac else None)
    if len(layers) > 254:
        raise MosaicError(f"{len(layers)} inputs: a mosaic takes at most 254")
    cells = grid.shape[0] * grid.shape[1]
    seams = [Seam(name, priority, cells) for name, priority, _ in layers]
    tally = np.zeros((2, len(layers)))  # valid cells, summed shares over covered cells
    covered_cells = 0
    out_path = Path(out_path)
    writers = (
        (out_path, "float32", NODATA),
        (out_path.with_name(f"{out_path.stem}_source.tif"), "uint8", 0),
        (out_path.with_name(f"{out_path.stem}_weight.tif"), "float32", np.nan),
    )
    with ExitStack() as stack:
        dem, source, weight = (
            stack.enter_context(CogWriter(path, grid.shape, kind, grid.transform, grid.crs, nodata))
            for path, kind, nodata in writers
        )
        for row, band in mosaic_bands(grid, len(layers)):
            heights, weights, context = band_layers(
                [path for _, _, path in layers], grid, row, band.shape[0], blend_px
            )
            blended = composite(heights, weights, seams, context)[context:]
            shares = _contributions([w[context:] for w in weights])
            covered = np.isfinite(blended)
            dem.write(row, dem_values(blended))
            source.write(row, np.where(covered, np.argmax(shares, axis=0) + 1, 0).astype(np.uint8))
            weight.write(row, np.where(covered, shares[0], np.nan).astype(np.float32))
            tally[0] += [np.isfinite(h[context:]).sum() for h in heights]
            tally[1] += [share[covered].sum() for share in shares]
            covered_cells += int(covered.sum())
    seam_figures = [seam.figures() for seam in seams if seam.beneath]
    return _figures(layers, tally, covered_cells, seam_figures, grid, blend_px, nac)


def _figures(
    layers: list[tuple[str, float, Path]],
    tally: np.ndarray,
    covered: int,
    seams: list[dict[str, Any]],
    grid: Grid,
    blend_px: float,
    nac: Path | str | None,
) -> dict[str, Any]:
    """The mosaic's figures from its inputs' tally (valid cells, summed shares over the
    ``covered`` cells) and its seams."""
    cells = grid.shape[0] * grid.shape[1]
    entries = [
        {
            "path": name,
            "priority": priority,
            "valid_fraction": float(valid / cells),
            "height_share": float(share / max(covered, 1)),
        }
        for (name, priority, _), valid, share in zip(layers, tally[0], tally[1])
    ]
    warnings = [
        f"{entry['path']} has no valid cell on the mosaic grid"
        for entry in entries
        if entry["valid_fraction"] == 0
    ]
    judged = [seam for seam in seams if "ok" in seam]
    return {
        "blend_px": blend_px,
        "crs": grid.crs,
        "posting_m": grid.posting_m,
        "size": [grid.shape[1], grid.shape[0]],
        "valid_fraction": covered / cells,
        "nac": str(nac) if nac else None,
        "inputs": entries,
        "seams": seams,
        "seams_ok": all(seam["ok"] for seam in judged) if judged else None,
        "warnings": warnings,
    }


def run(context: StageContext) -> dict[str, Any]:
    """The mosaic stage: this job's OHRC DEM (``offset``'s dem.tif, voids kept: the fill
    stage's output has none left to blend over) over the reference DTM on the DEM's own
    grid, blended over spec ``blend_px`` cells."""
    dem = context.inputs["offset"] / "dem.tif"
    reference = reference_of(context.spec)
    blend_px = context.spec["blend_px"]
    if reference is None:
        pass_through(dem.parent, context.out, ("dem.tif",))
        valid, cells = 0, 0
        for _, _, heights in dem_bands(dem):
            valid, cells = valid + int(np.isfinite(heights).sum()), cells + heights.size
        return {
            "skipped": "no reference_dtm: the DEM passes through",
            "blend_px": blend_px,
            "valid_fraction": valid / cells,
            "warnings": [],
        }
    return mosaic([(dem, 1.0)], context.out / "dem.tif", blend_px, Grid.of(dem), reference)
