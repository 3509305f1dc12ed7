"""Normalised cross-correlation block matching along rows (compiled with numba).

For rectified images L and R and every left pixel (row y, column x), the disparity d in
[0, levels) maximising the NCC of the (2r+1)^2 windows around L[y, x] and R[y, x + d] is
found by an exhaustive sweep over d. The NCC is formed from running box sums: per row, the
column sums of L[x] R[x + d] over the window's rows are updated by one row in and one row
out, and slid along the row by one column in and one out, each step a few float32
operations per level; with the windows' means and inverse deviations precomputed, the
score follows as cov(L, R) / (sigma_L sigma_R). One cost volume serves both directions: the
left-to-right winners are the maxima over d at each left pixel, the right-to-left winners
the maxima over the left pixels x = j - d of each right pixel j, kept for one row at a time.
Sub-pixel disparity comes from a parabola through the three scores around the peak.
Windows touching the image border or a no-data (NaN) pixel give no match, and left windows
without statistics (no-data, textureless) take no part in either direction (the sums
only slide past them); the scored columns of a cell are those between its first and last
left pixels with statistics, so the no-data frame around a turned chip costs little.

A pixel's levels run as one explicit vector loop, 8 float32 levels a step
(``pipeline.matching.ncc_steps``; a cell's level count rounded up to whole steps, the
levels beyond it left out of the winners): the maxima over the levels (the left pixel's
best level, each right pixel's best left pixel) are taken over int32 keys that hold the
score's order in their high bits and the level in their low bits, and bands of
rows run in parallel threads. The images are centred on their mean before the products
are summed (the NCC does not change), which keeps the float32 running sums far from
cancellation.
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass

import numba
import numpy as np

from pipeline.errors import OhrcError
from pipeline.matching.ncc_steps import STEP, pixel_levels

MIN_DEVIATION = 1e-4
"""Windows whose standard deviation is below this (normalised units) are textureless."""
BLOCK_ROWS = 64
"""Rows swept by one thread from one set of running sums (its start costs 2r rows)."""


@dataclass(frozen=True)
class MatchResult:
    """Sub-pixel disparity (NaN where invalid), its NCC score (NaN where no window fits or
    the left window has no statistics, 0 where no level scores above 0: no match), and
    whether the left-right check passed."""

    disparity: np.ndarray  # float32 (H, W), in [0, levels)
    score: np.ndarray  # float32 (H, W)
    lr_consistent: np.ndarray  # bool (H, W)


def match(
    left: np.ndarray,
    right: np.ndarray,
    levels: int,
    radius: int,
    min_score: float = 0.5,
    cells: np.ndarray | None = None,
) -> MatchResult:
    """Best disparity per left pixel over [0, levels): the right image is compared at
    columns x .. x + levels - 1 (columns beyond its width count as no data). Sub-pixel by a
    parabola through the three scores around the peak; invalid where the score is below
    ``min_score`` (>= 0) or not above 0, the left window is textureless, or the
    right-to-left winner differs by more than one level. ``cells`` (int64 rows of y0, y1,
    lo, hi, first, count) narrow the search of the left pixels in rows y0 .. y1 - 1,
    columns lo .. hi - 1 to the levels first .. first + count - 1 (``search_cells``;
    default: every level everywhere)."""
    h, w = left.shape
    if right.shape[0] != h or levels < 1 or radius < 1 or not min_score >= 0:
        raise OhrcError(
            f"matching needs images of equal heights, levels >= 1, a window radius >= 1 "
            f"and a lowest score >= 0: got {h} and {right.shape[0]} rows, {levels} "
            f"levels, radius {radius}, lowest score {min_score}"
        )
    if cells is None:
        cells = search_cells(h, w, radius, BLOCK_ROWS, w, np.zeros(1, np.int64), np.full(1, levels))
    left_c, mean_l, inv_l = _prepare(left, w, radius, False)
    # every column searched, and those of the levels of a cell's last vector step beyond it
    right_c, b_r, a_r = _prepare(right, w + levels + STEP - 2, radius, True)
    disparity = np.full((h, w), np.nan, np.float32)
    score = np.full((h, w), np.nan, np.float32)
    consistent = np.zeros((h, w), np.bool_)
    with numba.parallel_chunksize(1):  # cells go to whichever thread is free
        _sweep(
            left_c,
            right_c,
            mean_l,
            inv_l,
            a_r,
            b_r,
            cells,
            levels,
            radius,
            np.float32(min_score),
            disparity,
            score,
            consistent,
        )
    return MatchResult(disparity, score, consistent)


def search_cells(
    h: int, w: int, radius: int, rows: int, columns: int, first: np.ndarray, count: np.ndarray
) -> np.ndarray:
    """The cells of an (h, w) image cut into blocks of ``rows`` x ``columns`` pixels over
    the matchable part (``radius`` from the border), block (i, j) searching the levels
    first[i, j] .. first[i, j] + count[i, j] - 1 (arrays broadcast to the blocks' grid)."""
    ys, xs = cell_starts(h, w, radius, rows, columns)
    grid = np.meshgrid(ys, xs, indexing="ij")
    first = np.broadcast_to(first, grid[0].shape)
    count = np.broadcast_to(count, grid[0].shape)
    return np.column_stack(
        [
            grid[0].ravel(),
            np.minimum(grid[0] + rows, h - radius).ravel(),
            grid[1].ravel(),
            np.minimum(grid[1] + columns, w - radius).ravel(),
            first.ravel(),
            count.ravel(),
        ]
    ).astype(np.int64)


def cell_starts(
    h: int, w: int, radius: int, rows: int, columns: int
) -> tuple[np.ndarray, np.ndarray]:
    """First row and first column of the cells of ``search_cells``."""
    return (
        np.arange(radius, max(h - radius, radius), rows),
        np.arange(radius, max(w - radius, radius), columns),
    )


def _prepare(
    image: np.ndarray, width: int, radius: int, right: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The image's first ``width`` columns (columns beyond it count as no data), centred on
    its mean with no-data set to 0, with the window means of the centred image and the
    inverse deviations (both 0 where a window leaves the image or touches no-data, the
    inverse also where the deviation is below ``MIN_DEVIATION``), all float32 (h, width);
    for the ``right`` image, the means times the inverses and the inverses over the
    window's pixel count (b_r and a_r of ``_sweep``) in their place."""
    image = np.ascontiguousarray(image, np.float32)
    sample = image[::8, ::8]
    sample = sample[np.isfinite(sample)]
    centre = float(sample.mean()) if sample.size else 0.0
    centred, mean, inverse = (np.zeros((image.shape[0], width), np.float32) for _ in range(3))
    with numba.parallel_chunksize(1):
        _window_stats(image, radius, centre, right, centred, mean, inverse)
    return centred, mean, inverse


@numba.njit(cache=True, parallel=True)
def _window_stats(image, r, centre, scaled, centred, mean, inverse):
    """Fill ``centred`` with image - centre (0 on no-data) and ``mean``, ``inverse`` with
    the windows' means and inverse deviations (left 0 where undefined; ``scaled``: as
    ``_stats_out``); the columns of the outputs beyond the image stay 0. Running sums in
    float64, BLOCK_ROWS rows per task."""
    h, w = image.shape
    width = min(w, centred.shape[1])
    k = 2 * r + 1
    n = k * k
    for y in numba.prange(h):
        for x in range(width):
            v = image[y, x]
            centred[y, x] = v - centre if np.isfinite(v) else 0.0
    n_blocks = max(0, (h - 2 * r + BLOCK_ROWS - 1) // BLOCK_ROWS) if w >= k else 0
    for block in numba.prange(n_blocks):
        y0 = r + block * BLOCK_ROWS
        y1 = min(y0 + BLOCK_ROWS, h - r)
        lo, hi = w, 0  # the columns holding data in the band's windows: none beyond
        for y in range(y0 - r, y1 + r):
            for x in range(w):
                if np.isfinite(image[y, x]):
                    lo, hi = min(lo, x), max(hi, x + 1)
        hi = min(hi, width + r)  # no window centred beyond the outputs
        if hi - lo < k:
            continue
        count, s1, s2 = np.zeros(hi - lo), np.zeros(hi - lo), np.zeros(hi - lo)
        boxes = np.zeros((3, hi - lo))  # over the whole window, per centre column
        for y in range(y0 - r, y0 + r + 1):
            _stats_rows(image[y, lo:hi], image[y, lo:hi], centre, 0.0, count, s1, s2)
        for y in range(y0, y1):
            if y > y0:
                entering, leaving = image[y + r, lo:hi], image[y - r - 1, lo:hi]
                _stats_rows(entering, leaving, centre, 1.0, count, s1, s2)
            _slide(count, s1, s2, r, boxes[0], boxes[1], boxes[2])
            stop = min(width, hi - r)  # the windows centred on columns lo + r .. stop - 1
            _stats_out(
                boxes[0],
                boxes[1],
                boxes[2],
                n,
                scaled,
                mean[y, lo + r : stop],
                inverse[y, lo + r : stop],
            )


@numba.njit(cache=True)
def _stats_rows(entering, leaving, centre, out, count, s1, s2):
    """Add the ``entering`` image row to the column sums of valid, v, v^2 (v the value
    minus ``centre``) and remove ``out`` times the ``leaving`` one (1, or 0: none)."""
    for x in range(entering.size):
        a, b = entering[x], leaving[x]
        a_ok, b_ok = np.isfinite(a), np.isfinite(b)
        va = a - centre if a_ok else 0.0
        vb = b - centre if b_ok else 0.0
        count[x] += (1.0 if a_ok else 0.0) - (out if b_ok else 0.0)
        s1[x] += va - out * vb
        s2[x] += va * va - out * vb * vb


@numba.njit(cache=True)
def _slide(count, s1, s2, r, box_c, box_1, box_2):
    """Window sums along one row of column sums (valid, v, v^2): box_*[i] for the window
    centred on column r + i. The three running sums advance side by side."""
    c, a1, a2 = 0.0, 0.0, 0.0
    for x in range(2 * r + 1):
        c, a1, a2 = c + count[x], a1 + s1[x], a2 + s2[x]
    box_c[0], box_1[0], box_2[0] = c, a1, a2
    for i in range(1, count.size - 2 * r):
        x = i + 2 * r
        c += count[x] - count[i - 1]
        a1 += s1[x] - s1[i - 1]
        a2 += s2[x] - s2[i - 1]
        box_c[i], box_1[i], box_2[i] = c, a1, a2


@numba.njit(cache=True, fastmath={"arcp", "contract", "nsz"})
def _stats_out(count, s1, s2, n, scaled, mean, inverse):
    """Means and inverse deviations from window sums (valid, v, v^2) of n pixels, as many
    as ``mean`` holds; 0 where a window is not full, the inverse 0 where textureless.
    ``scaled``: the means times the inverses and the inverses over n instead (float32
    products of the float32 values)."""
    over_n = np.float32(1.0 / n)
    for i in range(mean.size):
        m = s1[i] / n
        deviation = np.sqrt(max(s2[i] / n - m * m, 0.0))
        full = count[i] > n - 0.5
        m32 = np.float32(m if full else 0.0)
        inv32 = np.float32(1.0 / deviation if full and deviation > MIN_DEVIATION else 0.0)
        mean[i] = m32 * inv32 if scaled else m32
        inverse[i] = inv32 * over_n if scaled else inv32


@numba.njit(cache=True, parallel=True, fastmath=True)
def _sweep(
    left, right, mean_l, inv_l, a_r, b_r, cells, levels, r, min_score, disparity, score, consistent
):
    """The matching sweep, cells in parallel, into ``disparity`` (NaN-filled), ``score``
    (NaN-filled) and ``consistent``. ``left``, ``right`` are centred with no-data set to 0;
    per right pixel a_r = inv_r / (2r+1)^2 and b_r = mean_r inv_r, so that NCC(x, d) =
    (box(x, d) a_r[x + d] - mean_l[x] b_r[x + d]) inv_l[x], box being the window sum of
    L[x'] R[x' + d]; it is 0 where either window has no statistics. A cell scores the left
    pixels up to count - 1 columns beyond its own on either side too, so that every right
    pixel its matches reach has all its left candidates for the left-right check."""
    h, w = left.shape
    for i in numba.prange(cells.shape[0]):
        y0, y1, out_lo, out_hi, first, n = cells[i]
        lo, hi = w, 0  # the scored columns with statistics
        for y in range(y0, y1):
            row = inv_l[y]  # indexed by unsigned offsets, as in _match_row
            for x in range(max(r, out_lo - n + 1), min(w - r, out_hi + n - 1)):
                if row[U(x)] > 0:
                    lo, hi = min(lo, x), max(hi, x + 1)
        if max(lo, out_lo) < min(hi, out_hi) and n > 0:
            held = -(-n // STEP) * STEP
            band = Band(y0, y1, lo, hi, out_lo, out_hi, first, n, held, levels, r, right.shape[1])
            _match_band(
                band,
                left,
                right.ravel(),
                mean_l,
                inv_l,
                a_r.ravel(),
                b_r.ravel(),
                min_score,
                disparity,
                score,
                consistent,
            )


Band = namedtuple("Band", "y0 y1 lo hi out_lo out_hi first n held levels r width")
"""Rows y0 .. y1 - 1 and columns lo .. hi - 1 scored from one set of running sums over the
levels first .. first + n - 1 (of ``levels`` in all) with windows of radius ``r``, the
results kept at columns out_lo .. out_hi - 1; ``width`` is the right image's. The sums
hold ``held`` levels, n rounded up to whole vector steps (``pipeline.matching.ncc_steps``),
those beyond the n-th left out of the winners."""


@numba.njit(cache=True, fastmath=True, inline="always")
def _match_band(
    band, left, right, mean_l, inv_l, a_r, b_r, min_score, disparity, score, consistent
):
    """One cell: the column sums over its first window's rows, then row by row."""
    r, wr, first = band.r, band.width, band.first
    n = band.held
    x0 = band.lo - r  # the first column of the column sums
    span = band.hi - band.lo
    column = np.zeros((span + 2 * r) * n, np.float32)  # [x - x0, d]: sums of L[x] R[x + d]
    for y in range(band.y0 - r, band.y0 + r):
        for x in range(x0, band.hi + r):
            _column_update(
                column,
                U((x - x0) * n),
                right,
                U(y * wr + x + first),
                U(y * wr + x + first),
                left[y, x],
                np.float32(0.0),
                U(n),
            )
    work = (
        np.zeros(n, np.float32),
        np.zeros(n, np.float32),
        np.zeros(span + n, np.int32),
        np.zeros(span, np.int32),
        np.zeros((2, span), np.float32),
    )
    for y in range(band.y0, band.y1):
        _match_row(band, y, column, work, left, right, mean_l, inv_l, a_r, b_r, score)
        _check_row(band, y, work, min_score, disparity, score, consistent)


@numba.njit(cache=True, fastmath=True, inline="always")
def _match_row(band, y, column, work, left, right, mean_l, inv_l, a_r, b_r, score):
    """Advance the column sums to row y and score its pixels: the best level into
    ``work`` (-1 where the left window has no statistics) with the scores beside it, the
    best score of the cell's own pixels into ``score``, and the right pixels' winners'
    keys into ``work``."""
    lo, hi, r, wr, first = band.lo, band.hi, band.r, band.width, band.first
    n = band.held
    box, ncc, rl_key, best, sides = work
    x0 = lo - r
    y_new, y_old = y + r, max(y - r - 1, 0)  # the rows entering and leaving the window
    on = np.float32(1.0) if y > band.y0 else np.float32(0.0)  # none leaves at the start
    for x in range(lo - r, lo + r):
        _column_update(
            column,
            U((x - x0) * n),
            right,
            U(y_new * wr + x + first),
            U(y_old * wr + x + first),
            left[y_new, x],
            on * left[y_old, x],
            U(n),
        )
    # element loops, not slice assignments: numba's parallel passes would turn those into
    # loops of their own and move them past the steps, whose writes they do not see
    for d in range(n):
        box[d] = 0.0
    for d in range(band.hi - band.lo + n):
        rl_key[d] = np.int32(-(2**31))
    for x in range(lo - r, lo + r):
        for d in range(n):
            box[d] += column[(x - x0) * n + d]
    mask = _level_mask(n)
    # rows as 1-D arrays indexed by unsigned offsets: no negative-index arithmetic
    entering, leaving, means, inverses = left[y_new], left[y_old], mean_l[y], inv_l[y]
    scores, below, above = score[y], sides[0], sides[1]
    for x in range(lo, hi):
        c, at = U(x + r), U(x - lo)
        places = (
            U((x + r - x0) * n),
            U((x - r - 1 - x0 if x > lo else x + r - x0) * n),  # the first pixel's weight is 0
            U(y_new * wr + x + r + first),
            U(y_old * wr + x + r + first),
            U(y * wr + x + first),
            at,
        )
        inverse = inverses[U(x)]
        values = (entering[c], on * leaving[c], np.float32(x > lo), means[U(x)], inverse)
        scoring = inverse != 0  # no statistics: slide the sums, take no part
        high = pixel_levels(
            column, right, box, a_r, b_r, ncc, rl_key, places, values, mask, U(band.n), scoring
        )
        if not scoring:
            best[at] = -1
            continue
        top = mask - (high & mask)
        best[at] = top
        if band.out_lo <= x < band.out_hi:
            scores[U(x)] = max(ncc[U(top)], np.float32(0.0))  # top is any level if none > 0
        below[at], above[at] = ncc[U(max(top - 1, 0))], ncc[U(min(top + 1, n - 1))]


@numba.njit(cache=True, inline="always")
def _check_row(band, y, work, min_score, disparity, score, consistent):
    """The left-right check of the cell's own pixels in row y against the right pixels'
    winners, the score threshold, and the sub-pixel disparity of the pixels that pass. A
    peak on an edge of a narrowed range is no match (the best may lie beyond it)."""
    _, _, rl_key, best, sides = work
    lo, n, first = band.lo, band.n, band.first
    mask = _level_mask(band.held)
    scores, checked, out = score[y], consistent[y], disparity[y]  # as in _match_row
    for x in range(max(lo, band.out_lo), min(band.hi, band.out_hi)):
        at = U(x - lo)
        top = best[at]
        if top < 0:
            continue
        ok = abs((rl_key[at + U(top)] & mask) - top) <= 1
        checked[U(x)] = ok
        cut = (top == 0 and first > 0) or (top == n - 1 and first + n < band.levels)
        peak = scores[U(x)]
        if ok and not cut and peak >= min_score and peak > 0:
            offset = _parabola(sides[0][at], peak, sides[1][at], top, n)
            out[U(x)] = first + top + offset


U = numba.uint64
"""Offsets into flat arrays are unsigned in the kernels: indexing then needs no check for
negative indices, and the loops over the levels compile to SIMD code. The sweep's
per-pixel reads and writes go through 1-D rows at unsigned offsets for the same reason:
with 2-D signed indices (a few instructions each to wrap negative ones) the full-level
match of the stereo benchmark's plain pair took 1.11 times as long (in one process, in
turns, 21 rounds)."""


@numba.njit(cache=True, fastmath=True, inline="always")
def _column_update(column, at, right, at_in, at_out, value_in, value_out, n):
    """column[at + d] += value_in right[at_in + d] - value_out right[at_out + d], d < n."""
    for d in range(n):
        column[at + d] += value_in * right[at_in + d] - value_out * right[at_out + d]


@numba.njit(cache=True, inline="always")
def _level_mask(n):
    """The int32 mask of the low bits that hold a level below ``n`` (0 for one level)."""
    mask = np.int32(0)
    while mask < n - 1:
        mask = np.int32(2 * mask + 1)
    return mask


@numba.njit(cache=True, fastmath=True, inline="always")
def _parabola(below, peak, above, top, levels):
    """Sub-pixel offset in [-0.5, 0.5] of the parabola through the scores at top - 1, top
    and top + 1 (0 at the ends of the range or where the scores do not curve down)."""
    if 0 < top < levels - 1:
        curvature = below - 2.0 * peak + above
        if curvature < 0:
            return min(max(0.5 * (below - above) / curvature, -0.5), 0.5)
    return 0.0
