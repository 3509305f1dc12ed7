"""Coarse-to-fine NCC matching: each level of an image pyramid narrows the search of the next.

The pair is halved (2 x 2 means, no-data where any of the four is) until the search range
is at most ``EXHAUSTIVE_LEVELS`` levels; that coarsest pair is matched over its whole range.
At each finer level the image is cut into cells of ``CELL_ROWS`` x ``CELL_COLUMNS`` pixels
and a cell searches only the levels spanned by the doubled coarse disparities over its
footprint (one coarse pixel wider on every side), ``MARGIN`` levels beyond on either side;
a cell without any coarse match searches every level, and a cell's level count is rounded
up to a multiple of ``LANES``. With smooth relief a cell searches a handful of levels
instead of all of them, so wide search ranges cost little. A narrowed cell also scores
the left pixels up to its level count beyond its sides (the left-right check needs every
left candidate of the right pixels it reaches): where the coarse pass found little, a row
of cells searching most levels would do twice the work of one sweep, so each row of cells
becomes one cell over the whole row and the union of their ranges wherever that scores
fewer pixel-levels (``_cheaper_rows``). The windows keep their size in pixels at every
level (a coarse window sees four times the ground). A peak on the edge of a narrowed range
is no match (``pipeline.matching.ncc``), so a coarse miss shows as a void rather than as a
wrong disparity.
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.matching.ncc import MatchResult, cell_starts, match, search_cells

EXHAUSTIVE_LEVELS = 16
"""Search ranges up to this many levels are matched exhaustively."""
CELL_ROWS, CELL_COLUMNS = 64, 256
"""Pixels of one cell at the finer level; one range of levels is searched per cell. A cell
also scores the n - 1 columns beyond either side for the left-right check (n its level
count): in one process, in turns, the sweep on the stereo benchmark's plain pair at 64
levels (16 a cell) took 0.92 and 0.93 times the time of 128-column cells in two runs
(0.97 and 1.08 on its rectified chips, whose rows of cells mostly search every level),
with the same valid pixels and NMAD; 32-row cells of 256 columns were faster on the
plain pair and slower on the chips."""
STEP = 4
"""Resolution ratio between two levels of the pyramid (a power of 2)."""
LANES = 8
"""A cell's level count is rounded up to a multiple of this: the float32 lanes of one AVX2
register, so that the sweep's loops over the levels end without scalar iterations (on
the plain pair at 64 levels, 128-column cells of 13 levels took longer than of 16)."""
MARGIN = 4
"""Levels searched beyond the coarse disparities' range on either side (a coarse level's
half-pixel error at the finer level, and as much again)."""


def coarse_to_fine(
    left: np.ndarray, right: np.ndarray, levels: int, radius: int, min_score: float
) -> MatchResult:
    """``pipeline.matching.ncc.match`` over [0, levels), the search narrowed by a pyramid
    (same arguments and result; ``right`` at least levels - 1 columns wider than
    ``left``, as the matcher compares it)."""
    h, w = left.shape
    if levels <= EXHAUSTIVE_LEVELS or min(h, w) < STEP * (4 * radius + 2):
        return match(left, right, levels, radius, min_score)
    small_left, small_right = left, right
    for _ in range(STEP.bit_length() - 1):
        small_left, small_right = halve(small_left), halve(small_right)
    coarse = coarse_to_fine(
        small_left, small_right, (levels + STEP - 1) // STEP + 1, radius, min_score
    ).disparity
    first, count = _cell_ranges(coarse, h, w, radius, levels)
    cells = search_cells(h, w, radius, CELL_ROWS, CELL_COLUMNS, first, count)
    return match(left, right, levels, radius, min_score, _cheaper_rows(cells, w, radius))


def halve(image: np.ndarray) -> np.ndarray:
    """The image at half resolution (float32): means of 2 x 2 blocks, NaN where any of the
    four is; an odd last row or column is dropped."""
    h, w = image.shape[0] // 2 * 2, image.shape[1] // 2 * 2
    even = np.ascontiguousarray(image[:h, :w], np.float32)
    # OpenCV's area resampling at exactly half is the mean of each 2 x 2 block (NaN in,
    # NaN out); numpy's reshaped mean gave the same bits at 40 times the time
    return cv2.resize(even, (w // 2, h // 2), interpolation=cv2.INTER_AREA)


def _cheaper_rows(cells: np.ndarray, w: int, radius: int) -> np.ndarray:
    """``cells`` (rows of ``search_cells``) with each row of cells (same y0) replaced by one
    cell over the whole matchable row and the union of their ranges where that scores no
    more pixel-levels: a cell of c columns and n levels scores about (c + 2 (n - 1)) n
    per row (``pipeline.matching.ncc``), one over the row (w - 2 radius) n."""
    out = []
    for y0 in np.unique(cells[:, 0]):
        row = cells[cells[:, 0] == y0]
        first, stop = row[:, 4].min(), (row[:, 4] + row[:, 5]).max()
        narrowed = ((row[:, 3] - row[:, 2] + 2 * (row[:, 5] - 1)) * row[:, 5]).sum()
        if (w - 2 * radius) * (stop - first) <= narrowed:
            row = np.array([[y0, row[0, 1], radius, w - radius, first, stop - first]])
        out.append(row)
    return np.concatenate(out).astype(np.int64)


def _cell_ranges(
    coarse: np.ndarray, h: int, w: int, radius: int, levels: int
) -> tuple[np.ndarray, np.ndarray]:
    """First level and level count per cell of ``search_cells(h, w, radius, CELL_ROWS,
    CELL_COLUMNS, ...)``, from the coarse disparity (coarse levels, NaN where none); the
    count a multiple of ``LANES`` unless it spans all ``levels``."""
    ys, xs = cell_starts(h, w, radius, CELL_ROWS, CELL_COLUMNS)
    rows = _footprints(ys, CELL_ROWS, h, coarse.shape[0])
    columns = _footprints(xs, CELL_COLUMNS, w, coarse.shape[1])
    low = _window_reduce(np.fmin, coarse, rows, columns)
    high = _window_reduce(np.fmax, coarse, rows, columns)
    found = np.isfinite(low)
    first = np.where(found, np.floor(STEP * np.where(found, low, 0)) - MARGIN, 0)
    last = np.where(found, np.ceil(STEP * np.where(found, high, 0)) + MARGIN, levels - 1)
    first = np.clip(first, 0, levels - 1).astype(np.int64)
    last = np.clip(last, first, levels - 1).astype(np.int64)
    count = np.minimum(-(-(last - first + 1) // LANES) * LANES, levels)
    return np.minimum(first, levels - count), count


def _footprints(starts: np.ndarray, size: int, extent: int, coarse: int) -> np.ndarray:
    """The coarse pixels (start, stop) (N, 2) under cells of ``size`` fine pixels starting
    at ``starts`` (ending at ``extent`` at most), one coarse pixel wider on either side,
    within the coarse image's ``coarse`` pixels."""
    stops = -(-np.minimum(starts + size, extent) // STEP) + 1
    return np.column_stack([np.maximum(starts // STEP - 1, 0), np.minimum(stops, coarse)])


def _window_reduce(
    reduce: np.ufunc, values: np.ndarray, rows: np.ndarray, columns: np.ndarray
) -> np.ndarray:
    """``reduce`` (np.fmin or np.fmax: NaN only where the whole window is) of ``values``
    over each window of rows (start, stop) x columns (start, stop), non-empty windows that
    may overlap: ``reduceat`` over the starts and stops side by side reduces [start, stop)
    at the starts' places (a NaN row and column appended, which the reductions ignore, let
    a stop be the end)."""
    values = np.pad(values, ((0, 1), (0, 1)), constant_values=np.nan)
    for axis, windows in ((1, columns), (0, rows)):  # the last axis first: numpy is faster
        reduced = reduce.reduceat(values, windows.ravel(), axis=axis)
        values = np.take(reduced, np.arange(0, 2 * len(windows), 2), axis=axis)
    return values
