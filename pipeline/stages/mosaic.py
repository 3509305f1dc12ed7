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
a lunar map projection (pipeline.formats.dtm refuses another body's CRS with the reason). The
mosaic is built in memory.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rasterio.transform import array_bounds
from rasterio.warp import transform_bounds
from scipy.ndimage import distance_transform_edt

from pipeline.coreg.steps import lattice_grid
from pipeline.errors import OhrcError
from pipeline.formats.dtm import read_dtm_info
from pipeline.formats.raster import Grid, read_dem, resample_onto, write_cog, write_dem
from pipeline.geometry.stats import nmad
from pipeline.parameters import Parameter
from pipeline.stage import StageContext
from pipeline.stages.dems import reference_of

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


def blend(layers: list[Layer], blend_px: float = BLEND_PX) -> Blend:
    """Composite layers (highest priority first) from the lowest up (module docstring)."""
    if not layers:
        raise MosaicError("a mosaic needs at least one DEM")
    weights = [edge_weights(np.isfinite(layer.heights), blend_px) for layer in layers]
    below = np.full(layers[0].heights.shape, np.nan)
    coverage = np.zeros(below.shape)
    seams = []
    for layer, weight in zip(reversed(layers), reversed(weights)):
        z = np.nan_to_num(layer.heights)
        new_coverage = weight + (1.0 - weight) * coverage
        with np.errstate(invalid="ignore", divide="ignore"):
            new = (weight * z + (1.0 - weight) * coverage * np.nan_to_num(below)) / new_coverage
        new[new_coverage <= 0] = np.nan
        if np.isfinite(below).any():
            seams.append(seam_figures(layer, weight, below, new))
        below, coverage = new, new_coverage
    return Blend(below, _contributions(weights), seams[::-1])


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


def seam_figures(
    layer: Layer, weight: np.ndarray, below: np.ndarray, new: np.ndarray
) -> dict[str, Any]:
    """The seam of ``layer`` over the composite ``below`` (module docstring): overlap
    cells, NMAD of the difference, pairs across the zone, mean and max step (m)."""
    overlap = np.isfinite(layer.heights) & np.isfinite(below)
    departure = new - below
    zones = []
    for a, b in ((np.s_[:-1, :], np.s_[1:, :]), (np.s_[:, :-1], np.s_[:, 1:])):
        across = (weight[a] != weight[b]) & np.isfinite(below[a]) & np.isfinite(below[b])
        zones.append(np.abs(departure[a] - departure[b])[across])
    steps = np.concatenate(zones)
    out: dict[str, Any] = {
        "input": layer.name,
        "priority": layer.priority,
        "overlap_cells": int(overlap.sum()),
        "zone_pairs": int(steps.size),
    }
    if steps.size == 0 or not overlap.any():
        out["note"] = "no overlap with the inputs beneath: no seam"
        return out
    spread = nmad(layer.heights[overlap] - below[overlap])
    mean_step = float(steps.mean())
    out.update(
        nmad_m=spread,
        mean_step_m=mean_step,
        max_step_m=float(steps.max()),
        bias_m=float(np.mean(layer.heights[overlap] - below[overlap])),
        step_to_nmad=mean_step / spread if spread > 0 else None,
        ok=bool(mean_step <= SEAM_NMAD_FACTOR * spread),
    )
    return out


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


def load_layers(inputs: list[tuple[Path, float]], grid: Grid, nac: Path | None) -> list[Layer]:
    """The inputs (highest priority first; ties keep their order) and the NAC beneath them,
    each reprojected onto the grid."""
    ordered = sorted(enumerate(inputs), key=lambda item: (-item[1][1], item[0]))
    layers = [
        Layer(str(path), float(priority), resample_onto(path, grid))
        for _, (path, priority) in ordered
    ]
    if nac is not None:
        lowest = min(float(priority) for _, priority in inputs) - 1.0
        layers.append(Layer(str(nac), lowest, resample_onto(nac, grid)))
    return layers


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
    cell's height) beside it. Returns the figures."""
    if not inputs:
        raise MosaicError("a mosaic needs at least one DEM")
    dems = [(Path(path), priority) for path, priority in inputs]
    for path in [path for path, _ in dems] + ([Path(nac)] if nac else []):
        _check_lunar(path)
    grid = grid or mosaic_grid([path for path, _ in dems], posting_m)
    layers = load_layers(dems, grid, Path(nac) if nac else None)
    if len(layers) > 254:
        raise MosaicError(f"{len(layers)} inputs: a mosaic takes at most 254")
    result = blend(layers, blend_px)
    out_path = Path(out_path)
    write_dem(result.heights, grid, out_path)
    shares = np.stack(result.contributions)
    covered = np.isfinite(result.heights)
    source = np.where(covered, shares.argmax(axis=0) + 1, 0).astype(np.uint8)
    write_cog(
        source, grid.transform, grid.crs, out_path.with_name(f"{out_path.stem}_source.tif"), 0
    )
    write_cog(
        np.where(covered, shares[0], np.nan).astype(np.float32),
        grid.transform,
        grid.crs,
        out_path.with_name(f"{out_path.stem}_weight.tif"),
        np.nan,
    )
    return _figures(layers, result, grid, blend_px, nac)


def _figures(
    layers: list[Layer], result: Blend, grid: Grid, blend_px: float, nac: Path | str | None
) -> dict[str, Any]:
    covered = np.isfinite(result.heights)
    entries = []
    for layer, share in zip(layers, result.contributions):
        valid = np.isfinite(layer.heights)
        entries.append(
            {
                "path": layer.name,
                "priority": layer.priority,
                "valid_fraction": float(valid.mean()),
                "height_share": float(share[covered].sum() / max(covered.sum(), 1)),
            }
        )
    warnings = [
        f"{entry['path']} has no valid cell on the mosaic grid"
        for entry in entries
        if entry["valid_fraction"] == 0
    ]
    judged = [seam for seam in result.seams if "ok" in seam]
    return {
        "blend_px": blend_px,
        "crs": grid.crs,
        "posting_m": grid.posting_m,
        "size": [grid.shape[1], grid.shape[0]],
        "valid_fraction": float(covered.mean()),
        "nac": str(nac) if nac else None,
        "inputs": entries,
        "seams": result.seams,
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
        heights, grid = read_dem(dem)
        write_dem(heights, grid, context.out / "dem.tif")
        return {
            "skipped": "no reference_dtm: the DEM passes through",
            "blend_px": blend_px,
            "valid_fraction": float(np.isfinite(heights).mean()),
            "warnings": [],
        }
    return mosaic([(dem, 1.0)], context.out / "dem.tif", blend_px, Grid.of(dem), reference)
