"""The coarse horizontal search of coregistration (pipeline.coreg.steps): ``CoarseShift`` and the
masked normalised cross-correlation (NCC) it runs on.

``CoarseShift`` finds horizontal offsets of up to several kilometres by masked NCC of
hillshades (``shade``) on a coarse common grid, over every shift that keeps enough overlap
within the search radius. The ``CANDIDATES`` highest NCC peaks are then checked on
heights: the one whose height differences (reference minus DEM), their plane removed
(``height_spreads``), have the smallest NMAD wins. Its confidence is the ratio of the next
candidate's NMAD to the winner's (``_confidence``: with and without the plane): 1 means two
equally good matches; a true match against NAC noise gives several.

Frames as in pipeline.coreg.steps: x east, y north (map metres of the DEM's CRS), heights in
metres; arrays are north-up grids whose row index grows southward, NaN = no data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import rasterio
from rasterio.warp import Resampling
from scipy import fft, ndimage

from pipeline.coreg.steps import (
    AlignmentRejected,
    Coreg,
    Elevation,
    common_grid,
    lattice_grid,
    translation,
)
from pipeline.formats.raster import Grid, hillshade
from pipeline.geometry.stats import nmad

SEARCH_M = 3000.0
"""Default radius (m) of the coarse horizontal search around the DEM's own position."""
MAX_SEARCH_CELLS = 1_000_000
"""The coarse search grid is coarsened until the search area holds at most this many cells."""
MIN_TEMPLATE_CELLS = 32
"""The coarse grid is never so coarse that the DEM spans fewer cells than this across."""
EXCLUSION_CELLS = 3.0
"""Least distance (coarse cells) between two candidate NCC peaks."""
CANDIDATES = 8
"""How many of the highest NCC peaks the coarse search checks on heights."""
MIN_CONFIDENCE = 1.5
"""Lowest accepted ratio of the next candidate's height NMAD to the best one's."""
MIN_PEAK_NCC = 0.25
"""Lowest NCC of the coarse search's best peak that is accepted."""
MIN_OVERLAP = 0.5
"""Least share of the DEM's valid coarse cells a candidate shift must keep on the reference."""


def masked_ncc(
    reference: np.ndarray, template: np.ndarray, min_overlap: int
) -> tuple[np.ndarray, np.ndarray]:
    """Normalised cross-correlation of ``template`` over ``reference`` (NaN = no data in
    either) at every integer placement, each computed over the cells both hold there.

    Returns (ncc, overlap) of shape (H + h - 1, W + w - 1): index (i, j) places the
    template's first cell on reference cell (i - h + 1, j - w + 1); ncc is NaN where fewer
    than ``min_overlap`` cells overlap or either side is constant there.
    """
    (rows, cols), (h, w) = reference.shape, template.shape
    shape = (rows + h - 1, cols + w - 1)
    fast = [fft.next_fast_len(n, real=True) for n in shape]
    mr, mt = np.isfinite(reference), np.isfinite(template)
    r = np.where(mr, reference - np.nanmean(reference), 0.0)
    t = np.where(mt, template - np.nanmean(template), 0.0)

    def spectrum(a: np.ndarray) -> np.ndarray:
        return fft.rfft2(a, fast, workers=-1)

    def spectrum_flipped(a: np.ndarray) -> np.ndarray:
        return fft.rfft2(a[::-1, ::-1], fast, workers=-1)

    def correlate(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return fft.irfft2(a * b, fast, workers=-1)[: shape[0], : shape[1]]

    fr = [spectrum(a) for a in (mr.astype(float), r, r * r)]
    ft = [spectrum_flipped(a) for a in (mt.astype(float), t, t * t)]
    overlap = np.rint(correlate(fr[0], ft[0]))
    with np.errstate(invalid="ignore", divide="ignore"):
        n = np.maximum(overlap, 1.0)
        sum_r, sum_t = correlate(fr[1], ft[0]), correlate(fr[0], ft[1])
        var_r = correlate(fr[2], ft[0]) - sum_r**2 / n
        var_t = correlate(fr[0], ft[2]) - sum_t**2 / n
        cov = correlate(fr[1], ft[1]) - sum_r * sum_t / n
        floor = 1e-9 * n
        ncc = cov / np.sqrt(np.maximum(var_r, floor) * np.maximum(var_t, floor))
    ncc[(overlap < min_overlap) | (var_r <= floor) | (var_t <= floor)] = np.nan
    return np.clip(ncc, -1.0, 1.0), overlap


def subcell_peak(ncc: np.ndarray, i: int, j: int) -> tuple[float, float]:
    """Sub-cell (row, col) offsets of a peak from 3-point parabolas (0 at an edge)."""

    def vertex(a: float, b: float, c: float) -> float:
        curvature = a - 2 * b + c
        if not np.isfinite(curvature) or curvature >= 0:
            return 0.0
        return float(np.clip(0.5 * (a - c) / curvature, -0.5, 0.5))

    rows, cols = ncc.shape
    di = vertex(ncc[i - 1, j], ncc[i, j], ncc[i + 1, j]) if 0 < i < rows - 1 else 0.0
    dj = vertex(ncc[i, j - 1], ncc[i, j], ncc[i, j + 1]) if 0 < j < cols - 1 else 0.0
    return di, dj


def ncc_peaks(ncc: np.ndarray, count: int) -> list[tuple[int, int]]:
    """Up to ``count`` local maxima of an NCC surface (NaN = not allowed), highest first,
    each farther than ``EXCLUSION_CELLS`` from every higher one."""
    filled = np.where(np.isfinite(ncc), ncc, -2.0)
    maxima = (filled == ndimage.maximum_filter(filled, size=3)) & np.isfinite(ncc)
    rows, cols = np.nonzero(maxima)
    chosen: list[tuple[int, int]] = []
    for k in np.argsort(-filled[rows, cols]):
        if all(np.hypot(rows[k] - r, cols[k] - c) > EXCLUSION_CELLS for r, c in chosen):
            chosen.append((int(rows[k]), int(cols[k])))
            if len(chosen) == count:
                break
    return chosen


def height_spreads(
    reference: np.ndarray, template: np.ndarray, placement: tuple[int, int], min_overlap: int
) -> tuple[float, float]:
    """NMADs (m) of reference minus template heights with the template placed at a
    ``masked_ncc`` index: once the plane fitted to them is removed, and as they are (both
    inf with fewer than ``min_overlap`` cells in common). The plane is the DEM's tilt,
    which the ICP after this search removes: the supplied cameras' attitude error tilts a
    DEM (1.7 % in the paper preset's region 1, where the true placement's spread was 2.99 m
    with it and 0.43 m without, against 3.70 and 2.74 m at the next candidate)."""
    h, w = template.shape
    padded = np.pad(reference, ((h - 1, h - 1), (w - 1, w - 1)), constant_values=np.nan)
    i, j = placement
    difference = padded[i : i + h, j : j + w] - template
    rows, cols = np.nonzero(np.isfinite(difference))
    if rows.size < max(min_overlap, 3):
        return float("inf"), float("inf")
    values = difference[rows, cols]
    design = np.column_stack([np.ones(rows.size), cols, rows]).astype(float)
    keep = np.ones(rows.size, bool)
    for _ in range(2):  # least squares, then again without the outliers it showed
        plane = np.linalg.lstsq(design[keep], values[keep], rcond=None)[0]
        misfit = values - design @ plane
        keep = np.abs(misfit - np.median(misfit)) <= 3 * max(nmad(misfit), 1e-6)
    return nmad(misfit), nmad(values)


def shade(heights: np.ndarray, posting: float) -> np.ndarray:
    """The feature both sides are correlated on: the mean of two hillshades with sun
    azimuths 90 deg apart (so relief of any orientation shows), altitude 45 deg."""
    return 0.5 * (hillshade(heights, posting, 315.0) + hillshade(heights, posting, 45.0))


@dataclass(frozen=True)
class Match:
    """One placement of the DEM on the reference found by ``CoarseShift``: its shift (m),
    NCC, height NMAD (m) with the plane of the differences removed, overlap (cells), and
    the height NMAD (m) with the plane kept."""

    dx: float
    dy: float
    ncc: float
    nmad_m: float
    overlap: int
    plain_nmad_m: float


class CoarseShift(Coreg):
    """Horizontal shift by masked NCC of hillshades, verified on heights (module
    docstring), in two levels: over the whole search area on a coarse grid (the
    reference's posting, or coarser until the area holds ``MAX_SEARCH_CELLS``), then around
    each of the ``CANDIDATES`` best coarse peaks on the common grid (``common_grid``),
    where the sub-cell peak and the height NMAD are taken.

    ``search_m`` bounds the shift; ``posting_m`` forces the coarse level's posting."""

    name = "coarse"

    def __init__(
        self,
        search_m: float = SEARCH_M,
        posting_m: float | None = None,
        min_confidence: float = MIN_CONFIDENCE,
        min_peak: float = MIN_PEAK_NCC,
    ) -> None:
        super().__init__()
        self.search_m, self.posting_m = search_m, posting_m
        self.min_confidence, self.min_peak = min_confidence, min_peak

    def _posting(self, reference: Elevation, dem: Elevation) -> float:
        if self.posting_m:
            return float(self.posting_m)
        posting = max(reference.grid.posting_m, dem.grid.posting_m)
        cells = reference.grid.shape[0] * reference.grid.shape[1]
        posting *= max(1.0, np.sqrt(cells / MAX_SEARCH_CELLS))
        west, south, east, north = dem.bounds()
        return max(
            min(posting, min(east - west, north - south) / MIN_TEMPLATE_CELLS),
            reference.grid.posting_m,
        )

    def _fit(self, reference: Elevation, dem: Elevation) -> np.ndarray:
        posting = self._posting(reference, dem)
        search = lattice_grid(reference.grid, reference.bounds(), posting)
        patch = lattice_grid(search, dem.bounds(), posting)
        ncc, _, dx, dy, _ = _correlate(
            reference, search, patch, dem.onto(patch, Resampling.average)
        )
        ncc[np.hypot(dx, dy) > self.search_m] = np.nan
        self.figures.update(posting_m=posting, search_m=self.search_m)
        if not np.isfinite(ncc).any():
            raise AlignmentRejected(
                "coarse search: no shift within the search radius keeps "
                f"{MIN_OVERLAP:.0%} of the DEM on the reference"
            )
        fine = common_grid(reference, dem)
        template = dem.onto(fine, Resampling.average)
        refined = [
            self._refine(reference, fine, template, dx[peak], dy[peak], 2 * posting)
            for peak in ncc_peaks(ncc, CANDIDATES)
        ]
        matches = _distinct(
            sorted((m for m in refined if m), key=lambda m: m.nmad_m), EXCLUSION_CELLS * posting
        )
        best = matches[0]
        confidence = _confidence(matches)
        self.figures.update(
            fine_posting_m=fine.posting_m,
            shift_x_m=best.dx,
            shift_y_m=best.dy,
            peak_ncc=best.ncc,
            candidates=len(matches),
            best_nmad_m=best.nmad_m,
            next_nmad_m=matches[1].nmad_m if len(matches) > 1 else None,
            confidence=float(min(confidence, 1e3)),
            overlap_cells=best.overlap,
        )
        if confidence < self.min_confidence or best.ncc < self.min_peak:
            following = matches[1].nmad_m if len(matches) > 1 else float("nan")
            raise AlignmentRejected(
                f"coarse search: low confidence (height NMAD {best.nmad_m:.2f} m at the best "
                f"match against {following:.2f} m at the next, ratio {confidence:.2f}, NCC "
                f"{best.ncc:.2f}; a ratio of {self.min_confidence} and an NCC of "
                f"{self.min_peak} are needed): the DEM and the reference DTM do not show the "
                "same relief within the search radius"
            )
        return translation(best.dx, best.dy)

    @staticmethod
    def _refine(
        reference: Elevation, fine: Grid, template: np.ndarray, cx: float, cy: float, reach: float
    ) -> Match | None:
        """The best placement within ``reach`` m of the coarse shift (cx, cy) on the fine
        grid, with its sub-cell shift and height NMAD (None if it has no valid placement)."""
        west, south, east, north = rasterio.transform.array_bounds(*fine.shape, fine.transform)
        window = lattice_grid(
            fine,
            (west + cx - reach, south + cy - reach, east + cx + reach, north + cy + reach),
            fine.posting_m,
        )
        ncc, overlap, dx, dy, heights = _correlate(reference, window, fine, template)
        ncc[np.hypot(dx - cx, dy - cy) > reach] = np.nan
        if not np.isfinite(ncc).any():
            return None
        row, col = np.unravel_index(np.nanargmax(ncc), ncc.shape)
        peak = (int(row), int(col))
        di, dj = subcell_peak(ncc, *peak)
        spread, plain = height_spreads(heights, template, peak, int(overlap[peak]))
        return Match(
            float(dx[peak] + dj * fine.posting_m),
            float(dy[peak] - di * fine.posting_m),
            float(ncc[peak]),
            spread,
            int(overlap[peak]),
            plain,
        )


def _correlate(
    reference: Elevation, search: Grid, patch: Grid, template: np.ndarray
) -> tuple[np.ndarray, ...]:
    """Masked NCC of the hillshades of ``template`` (heights on ``patch``) over the
    reference averaged onto ``search`` (same posting): (ncc, overlap, dx, dy, reference
    heights on ``search``), with the shift (m) of the DEM that each placement means."""
    posting = search.posting_m
    shaded = shade(template, posting)
    min_overlap = max(int(MIN_OVERLAP * np.isfinite(shaded).sum()), 16)
    heights = reference.onto(search, Resampling.average)
    ncc, overlap = masked_ncc(shade(heights, posting), shaded, min_overlap)
    h, w = template.shape
    i, j = np.mgrid[0 : ncc.shape[0], 0 : ncc.shape[1]]
    rows = i - (h - 1) - round((search.transform.f - patch.transform.f) / posting)
    cols = j - (w - 1) - round((patch.transform.c - search.transform.c) / posting)
    return ncc, overlap, cols * posting, -rows * posting, heights


def _confidence(matches: list[Match]) -> float:
    """How far the best match (first: the smallest height NMAD with the plane removed)
    stands out from the next: the ratio of their NMADs, or, where the NMADs with the plane
    kept rank the same match first, the larger of that ratio and theirs (1e3 for a single
    match); 1 when the two rankings disagree on the best. Removing the plane rescues a
    tilted DEM (region 1 of the paper preset: 1.24 with the plane, 6.4 without); on a DEM
    of a few hundred cells the plane takes up part of the relief too (a 64 m window of
    the tiny preset: 1.44 without it), where the plain NMADs tell the candidates apart."""
    if len(matches) < 2:
        return 1e3
    plain = sorted(matches, key=lambda m: m.plain_nmad_m)
    if plain[0] is not matches[0]:
        return 1.0
    return max(
        matches[1].nmad_m / max(matches[0].nmad_m, 1e-6),
        plain[1].plain_nmad_m / max(plain[0].plain_nmad_m, 1e-6),
    )


def _distinct(matches: list[Match], apart_m: float) -> list[Match]:
    """The matches (best first) without those within ``apart_m`` of a better one."""
    kept: list[Match] = []
    for match in matches:
        if all(np.hypot(match.dx - k.dx, match.dy - k.dy) > apart_m for k in kept):
            kept.append(match)
    return kept
