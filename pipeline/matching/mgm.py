"""More-global matching (MGM): census costs aggregated semi-globally over 8 directions.

Cost: the Hamming distance of the 5 x 5 census transforms (24 bits: neighbour darker than
the centre) of the left pixel x and the right pixel x + d; a census window touching no
data gives the uninformative cost ``CENSUS_BITS / 2`` at every level.
Aggregation: as in semi-global matching, a path cost L_r(p, d) is propagated along each of
8 directions r, penalising a change of one level by ``P1`` and larger changes by ``P2``;
MGM's recursion takes the mean of the terms from two already visited neighbours, p - r and
p - r' (r' the direction turned by +90 degrees), instead of p - r alone, so that every path
cost sees a 2-D neighbourhood and the streaks of plain SGM fade. The disparity is the
minimum over the levels of the sum S of the 8 path costs, with a parabola through S around
it, kept where the right-to-left minimum (over the left pixels x = j - d of each right
pixel j) agrees within one level, where the minimum is unique (below ``UNIQUENESS`` times
the least S more than one level away), where the pixel's own census cost there is at most
``MAX_COST`` and where the right census window holds data.

Search: coarse to fine, as ASP's semi-global matcher does. Above ``2 * BAND`` levels the
pair at half resolution is matched first over half the range, halved again while the
range is above one band (``MAX_HALVINGS`` levels down at most), the coarsest searched
over its whole range: at 64 levels the quarter resolution searches 16 levels, one vector
step, where a coarse range of half the finer one plus a level (18, padded to 32) made
MGM 8-9 % slower on the stereo benchmark's plain pair, with the same disparities there.
Each pixel then searches only a band of ``BAND`` levels centred on its doubled coarse
disparity (``band_starts``), and a predecessor's path costs are moved onto the pixel's
band, levels outside its own band counting as unreachable. A minimum on the inner edge
of a band is no match (the true one may lie beyond), and at the finest level a pixel
whose coarse pixel found no match finds none either (its band, taken from the nearest
coarse match, is a guess: on the stereo benchmark's pair 60 % of such matches were more
than a level off). On that pair the valid pixels and those more than a level off (94.3 %
and 4.3 %) are then those of the exhaustive search (95.0 % and 4.4 %; 93.3 % and 3.5 %
against 94.2 % and 3.8 % with the uniqueness rule, 91.0 % and 2.4 % with the cost rule
too). The work per pixel is that of ``BAND`` levels whatever the search range.

Path costs are uint16 in half census bits (L <= 2 * 24 + P2 = 96, S <= 8 * 96), so a
band's 16 levels are one SIMD register: costs, path costs and minima are computed 16
levels at a time by the vector steps of ``pipeline.matching.simd`` (a band of the
exhaustive search is padded to a multiple of 16 levels that never win). Memory is
bounded by tiles of ``TILE_ROWS`` x ``TILE_COLUMNS`` pixels with margins, discarded, for
the paths to settle (``TILE_MARGIN`` px) and, across the columns, for the right-to-left
check to see every left candidate of a right pixel (a band): each tile holds its cost
volume (uint8) and S (uint16) where its rows hold left data (the no-data frame around a
turned chip costs nothing), and a direction's path costs of ``SLOTS`` lines of pixels
only, the lines being visited and the one before; tiles run in parallel threads. A tile of
256 x 512 pixels (7.5 MB with its margins) stays in the processor's caches: one thread
aggregated a direction in 10.6 ns a pixel there, 14.5 ns over 256 full rows of 2048
columns (28 MB), on the stereo benchmark's plain pair, pixel by pixel. With bands of
one step, the pixels of a line whose predecessors lie inside the tile run as one vector
loop (``line_steps_across``; ``line_pair_after`` where one predecessor is the pixel
visited before, along an axis): predecessors are moved onto the pixel's levels in
registers, and the pixel visited before stays there. A pixel's steps then wait on the
one before only through its path costs and their least, and ``line_pair_after`` runs two
lines at once so that the processor overlaps the two lines' chains. In one run on the
plain pair, a direction along an axis took 4.0 ns a pixel there against 7.1 ns on one
line at a time, a diagonal one 4.4 ns (7.5 to 11.9 ns pixel by pixel); MGM on the
benchmark's rectified chips, where a fifth to a third of the pixels' bands start on
another level than a neighbour's, took 0.46 s against 0.72 s pixel by pixel.
"""

from __future__ import annotations

import cv2
import numba
import numpy as np

from pipeline.matching.pyramid import halve
from pipeline.matching.simd import (
    BIG,
    LANES,
    census_step,
    least_apart,
    line_pair_after,
    line_steps_across,
    path_step,
    winner_step,
)

CENSUS_RADIUS = 2
CENSUS_BITS = (2 * CENSUS_RADIUS + 1) ** 2 - 1
P1, P2 = np.uint16(8), np.uint16(48)
"""Path penalties (half census bits, the path costs' unit) for a change of one level and of
more than one level."""
TILE_ROWS, TILE_COLUMNS, TILE_MARGIN = 256, 512, 16
DIRECTIONS = ((1, 0), (0, 1), (-1, 0), (0, -1), (1, 1), (-1, -1), (-1, 1), (1, -1))
"""The 8 directions r (dx, dy) along which the path costs propagate."""
BAND = 16
"""Levels a pixel searches around its doubled coarse disparity at each finer level."""
MIN_SIZE = 64
"""Pixels the smaller side of a pyramid level keeps at least."""
UNIQUENESS = np.float32(0.95)
"""A match's summed cost must be below this share of the next best outside its
neighbours (OpenCV's SGBM keeps 5 % too)."""
MAX_COST = CENSUS_BITS // 3
"""A match's own census cost (bits) at most: where more than a third of the bits differ,
the disparity came from the neighbours' path costs, not from the images (shadow, relief
the two views see differently). On the steepest region of ``ohrc bench paper`` it took
MGM's RMSE from 2.72 to 0.47 m (with 9 bits: 2.43 m); on the stereo benchmark's pair the
valid pixels went from 93.3 to 91.0 % and those more than a level off from 3.5 to 2.4 %."""
MAX_HALVINGS = 2
"""Pyramid levels below the full resolution at most: the coarsest searches its whole range
(on the steepest region of ``ohrc bench paper``, 510 levels, five halvings let the
coarsest level, 64 px wide, misplace whole slopes: RMSE 4.85 m against 3.85 m with two,
both before the uniqueness rule)."""
PAD_COST = np.uint8(255)
"""Census cost of the padding levels beyond a band: their path costs (at least 510) stay
above every level of the band's (at most 96), so they never win, never lower a
neighbour's term and never lower a pixel's least path cost."""


def tile_bytes(width: int, band: int) -> int:
    """Bytes one thread's tile arrays take (``tile_space``), for an image ``width`` columns
    wide and a band of ``band`` levels a pixel."""
    return sum(array.nbytes for array in tile_space(width, band, 1))


def tile_space(width: int, band: int, threads: int) -> tuple[np.ndarray, ...]:
    """The arrays each of ``threads`` threads holds its tiles in (a row each, for the
    largest tile of an image ``width`` columns wide, a band of ``band`` levels a pixel):
    the cost (uint8) and summed (uint16) volumes over the padded band, the bands' first
    levels (int32), ``SLOTS`` lines of path costs (uint16, padded bands, with the bands
    for moved predecessors and the one before them all) and their least, a row's
    disparities (float32). Made once a call by numpy, whose large arrays the kernel backs
    with huge pages where it allows them: a 4 KB page's first touch took about 4.5 us on
    the benchmark host, and the stereo benchmark's MGM, run between the other matchers,
    touched 8 000 fresh pages a call with arrays made tile by tile."""
    rows, levels = TILE_ROWS + 2 * TILE_MARGIN, _padded(band)
    columns = min(width, TILE_COLUMNS + 2 * max(TILE_MARGIN, band))
    longest = max(rows, columns)
    volume = (threads, rows * columns * levels)
    return (
        np.empty(volume, np.uint8),
        np.empty(volume, np.uint16),
        np.empty((threads, rows * columns), np.int32),
        np.empty((threads, (SLOTS * longest + 3) * (levels + 2)), np.uint16),
        np.empty((threads, SLOTS * longest), np.uint16),
        np.empty((threads, columns), np.float32),
    )


def mgm(left: np.ndarray, right: np.ndarray, levels: int) -> np.ndarray:
    """Disparity (float32 levels, left x matches right x + d; NaN where invalid) of a
    rectified pair (float32, NaN for no data); ``right`` is compared at columns
    x .. x + levels - 1 (columns beyond its width count as no data). Searched coarse to
    fine (``_search``) above ``2 * BAND`` levels, exhaustively up to that (a band's edge
    rule and guessed bands cost 2 % of the valid pixels at 30 levels); a pixel whose band
    was a guess has no match."""
    disparity, guessed = _search(left, right, levels, MAX_HALVINGS if levels > 2 * BAND else 0)
    disparity[guessed] = np.nan
    return disparity


def _search(
    left: np.ndarray, right: np.ndarray, levels: int, halvings: int
) -> tuple[np.ndarray, np.ndarray]:
    """The disparity (as ``mgm``) and where the pixel's band was a guess (bool): above
    ``BAND`` levels, ``halvings`` > 0 and a large enough pair, the pair at half
    resolution is matched first over half the range (levels 0 .. ceil(levels / 2) - 1,
    whose doubles span the range; with one halving less) and each pixel then
    searches the ``BAND`` levels around its doubled coarse disparity, or around the
    nearest coarse match's where its coarse pixel found none (a guess: kept at the coarser
    levels, so that voids do not grow level by level)."""
    h, w = left.shape
    if levels > BAND and min(h, w) >= 2 * MIN_SIZE and halvings > 0:
        coarse, _ = _search(halve(left), halve(right), (levels + 1) // 2, halvings - 1)
        first = band_starts(coarse, (h, w), levels)
        if first is not None:
            guessed = _doubled(~np.isfinite(coarse), (h, w))
            return match_bands(left, right, levels, first, BAND), guessed
    full = np.zeros((h, w), np.int32)
    return match_bands(left, right, levels, full, levels), np.zeros((h, w), np.bool_)


def match_bands(
    left: np.ndarray, right: np.ndarray, levels: int, first: np.ndarray, band: int
) -> np.ndarray:
    """MGM's disparity (as ``mgm``) where pixel (y, x) searches the ``band`` levels
    first[y, x] .. first[y, x] + band - 1 (int32 starts, the band within [0, levels))."""
    census_l, ok_l = census(left)
    # the right row reaches as far as the widest band read from its last left pixel
    census_r, ok_r = census(right, max(right.shape[1], left.shape[1] + levels) + _padded(band))
    disparity = np.full(left.shape, np.nan, np.float32)
    rows, columns = (
        np.arange(0, left.shape[0], TILE_ROWS),
        np.arange(0, left.shape[1], TILE_COLUMNS),
    )
    starts = np.stack(np.meshgrid(rows, columns, indexing="ij"), axis=-1).reshape(-1, 2)
    space = tile_space(left.shape[1], band, numba.get_num_threads())
    with numba.parallel_chunksize(1):
        _tiles(census_l, ok_l, census_r, ok_r, first, band, levels, starts, disparity, space)
    return disparity


def band_starts(coarse: np.ndarray, shape: tuple[int, int], levels: int) -> np.ndarray | None:
    """The first level (int32) of each full-resolution pixel's band of ``BAND`` levels:
    centred on the doubled coarse disparity (coarse levels, NaN where none; a 3 x 3
    median, pixels without one take their nearest coarse match's), within [0, levels);
    None when the coarse level matched nothing."""
    valid = np.isfinite(coarse)
    if not valid.any():
        return None
    filled = cv2.medianBlur(nearest_filled(coarse, valid), 3)
    # taken per coarse pixel, then repeated: the same values as at full resolution
    first = np.clip(np.rint(2 * filled) - BAND // 2, 0, levels - BAND).astype(np.int32)
    return _doubled(first, shape)


def nearest_filled(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``values`` (float32) with each invalid pixel taking the value of a valid pixel at the
    least distance from it (OpenCV's distance transform with pixel labels, 5 x 5 mask: on
    a 1024 x 1024 image with 1.5 % scattered invalid pixels and a 100 x 120 hole, every
    chosen pixel lay at the exact Euclidean least distance, in 10 ms against scipy's exact
    transform's 64 ms; ties go either way)."""
    holes = ~valid
    _, labels = cv2.distanceTransformWithLabels(
        holes.view(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    filled = values.astype(np.float32)
    # the labels number the valid pixels in row-major order, as boolean indexing takes them
    filled[holes] = filled[valid][labels[holes] - 1]
    return filled


def _doubled(coarse: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A half-resolution array (float32, int32 or bool) at full resolution ``shape``: each
    coarse pixel repeated over its 2 x 2 block, the last row and column repeated over an odd
    remainder (OpenCV's nearest-neighbour resize to exactly twice the size: 8 against
    100 ms for numpy's repeat and pad on the benchmark's rectified chips)."""
    h, w = shape
    source = coarse.view(np.uint8) if coarse.dtype == np.bool_ else coarse
    size = (2 * source.shape[1], 2 * source.shape[0])
    full = cv2.resize(source, size, interpolation=cv2.INTER_NEAREST)
    if (w, h) != size:
        full = cv2.copyMakeBorder(full, 0, h - size[1], 0, w - size[0], cv2.BORDER_REPLICATE)
    return full.view(np.bool_) if coarse.dtype == np.bool_ else full


def census(image: np.ndarray, columns: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The 5 x 5 census transform (uint32, bit set where a neighbour is darker than the
    centre) and whether the window is free of no data (bool: the data mask eroded by the
    window, OpenCV), over ``columns`` columns (the image's by default; those beyond it
    hold no data)."""
    image = np.ascontiguousarray(image, np.float32)
    shape = (image.shape[0], max(columns or 0, image.shape[1]))
    bits = np.zeros(shape, np.uint32)
    _census(image, CENSUS_RADIUS, bits)
    finite = np.zeros(shape, np.uint8)
    finite[:, : image.shape[1]] = np.isfinite(image)
    window = np.ones((2 * CENSUS_RADIUS + 1,) * 2, np.uint8)
    ok = cv2.erode(finite, window, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return bits, ok.view(np.bool_)


@numba.njit(cache=True, parallel=True)
def _census(image, r, bits):
    """Rows in parallel; within a row, one pass over its columns per neighbour (SIMD)."""
    h, w = image.shape  # bits may hold more columns: left as they are
    for y in numba.prange(r, h - r):
        centre = image[y, r : w - r]
        code = np.zeros(w - 2 * r, np.uint32)
        for i in range(-r, r + 1):
            for j in range(-r, r + 1):
                if i != 0 or j != 0:
                    row = image[y + i, r + j : w - r + j]
                    for x in range(w - 2 * r):
                        code[x] = (code[x] << np.uint32(1)) | np.uint32(row[x] < centre[x])
        bits[y, r : w - r] = code


@numba.njit(cache=True, parallel=True)
def _tiles(census_l, ok_l, census_r, ok_r, first, band, levels, starts, disparity, space):
    """The tiles whose first pixels are ``starts`` (rows of y, x), in parallel: each over
    its rows and columns with margins, trimmed to where they hold left data, in its
    thread's row of ``space`` (``tile_space``), its own pixels' disparities written."""
    h, w = census_l.shape
    width = _padded(band)
    margin = max(TILE_MARGIN, band)  # columns: a right pixel's left candidates lie a band apart
    for t in numba.prange(starts.shape[0]):
        y0, x0 = starts[t, 0], starts[t, 1]
        y1, x1 = min(y0 + TILE_ROWS, h), min(x0 + TILE_COLUMNS, w)
        top, bottom = max(y0 - TILE_MARGIN, 0), min(y1 + TILE_MARGIN, h)
        lo, hi = _data_columns(ok_l, top, bottom, max(x0 - margin, 0), min(x1 + margin, w))
        if max(lo, x0) >= min(hi, x1):
            continue
        own = numba.get_thread_id()
        rows, columns = bottom - top, hi - lo
        starts_here = space[2][own, : rows * columns].reshape((rows, columns))
        starts_here[:] = first[top:bottom, lo:hi]
        cost = space[0][own, : rows * columns * width].reshape((rows, columns, width))
        _costs(census_l, ok_l, census_r, ok_r, starts_here, band, top, lo, cost)
        total = space[1][own, : cost.size].reshape(cost.shape)
        total[:] = 0
        longest = max(rows, columns)
        # SLOTS lines of bands, two for moved predecessors, one before them (``_moved``)
        lines = space[3][own, : (SLOTS * longest + 3) * (width + 2)][width + 2 :]
        lows = space[4][own, : SLOTS * longest]
        for dx, dy in DIRECTIONS:
            _aggregate(cost, starts_here, lines, lows, total, dx, dy)
        out = space[5][own, :columns]
        own_lo, own_hi = max(x0, lo), min(x1, hi)  # its own columns holding data
        for y in range(y0, y1):
            i, row_ok = y - top, ok_l[y, lo:hi]
            out[:] = np.nan
            _winners(total[i], cost[i], starts_here[i], band, row_ok, ok_r[y, lo:], levels, out)
            disparity[y, own_lo:own_hi] = out[own_lo - lo : own_hi - lo]


@numba.njit(cache=True)
def _data_columns(ok, top, bottom, start, stop):
    """The columns [lo, hi) of ``start`` .. ``stop`` - 1 holding data (``ok``) in any of
    the rows ``top`` .. ``bottom`` - 1; lo >= hi where none does. Each row is read from
    either end up to its first data pixel, or up to the columns already found."""
    lo, hi = stop, start
    for y in range(top, bottom):
        a = start
        while a < lo and not ok[y, a]:
            a += 1
        lo = min(lo, a)
        if lo == stop:  # no data yet, this row read whole
            continue
        b = stop
        while b > hi and not ok[y, b - 1]:
            b -= 1
        hi = max(hi, b)
    return lo, hi


@numba.njit(cache=True)
def _padded(band):
    """Levels a band of ``band`` levels is held as: a whole number of ``LANES`` steps."""
    return -(-band // LANES) * LANES


@numba.njit(cache=True)
def _costs(census_l, ok_l, census_r, ok_r, first, band, top, lo, cost):
    """The cost volume ``cost`` (rows, columns, width) of the tile whose pixel (0, 0) is
    the image's (top, lo): uint8 Hamming distances at the levels first[y, x] .. first[y,
    x] + band - 1, ``CENSUS_BITS // 2`` where either census window touches no data or the
    level reaches beyond the right row, ``PAD_COST`` at the padding levels band .. width -
    1. The loop over the levels holds no branch (SIMD)."""
    rows, columns, width = cost.shape
    half = np.uint8(CENSUS_BITS // 2)
    cost[:] = half
    flat = cost.ravel()
    for i in range(rows):
        y = top + i
        codes, ok = census_r[y], ok_r[y]
        for k in range(columns):
            x = lo + k
            if not ok_l[y, x]:
                continue
            code, start, at = census_l[y, x], x + first[i, k], (i * columns + k) * width
            for d in range(0, width, LANES):
                census_step(codes, U(start + d), code, ok, half, flat, U(at + d))
    cost[:, :, band:] = PAD_COST


@numba.njit(cache=True)
def _aggregate(cost, first, lines, lows, total, dx, dy):
    """Path costs along direction (dx, dy) with MGM's two predecessors p - r and p - r'
    (r' = (-dy, dx)), added to ``total``. The pixels are visited line by line (rows, or
    columns where both predecessors lie in the previous column), in an order where both
    predecessors come first: each lies in the previous line or earlier in the current one,
    so only ``SLOTS`` lines of path costs are kept (``lines``: SLOTS x line length x
    (width + 2), each band padded by ``BIG`` on either side; ``lows``: their least).
    ``first`` (rows, w) holds the level each band starts at."""
    rows, w, width = cost.shape
    ax, ay, bx, by = dx, dy, -dy, dx  # p - (ax, ay) and p - (bx, by) precede p
    by_columns = ax != 0 and bx != 0 and ay != by  # both predecessors in the last column
    if by_columns:
        outer_n, inner_n = w, rows
        outer_step = ax  # x ascending when the predecessors lie left
        inner_step = 1
    else:
        outer_n, inner_n = rows, w
        outer_step = ay if ay != 0 else by
        inner_step = ax if ax != 0 else bx
    # each predecessor: its offset along the line, whether it lies in the line being
    # visited (else in the one before), its flat offset in the tile
    along = (-ay, -by) if by_columns else (-ax, -bx)
    same = (ax == 0, bx == 0) if by_columns else (ay == 0, by == 0)
    back = (ay * w + ax, by * w + bx)
    pitch = (w, 1) if by_columns else (1, w)  # flat steps along and across the lines
    stride = U(width + 2)
    for s in range(SLOTS * inner_n):
        lines[s * stride] = BIG
        lines[s * stride + U(width + 1)] = BIG
    costs, totals, starts = cost.ravel(), total.ravel(), first.ravel()
    moved = U(SLOTS * inner_n) * stride  # two more bands: predecessors moved onto p's levels
    # runs of a line's pixels (``_run``) for bands of one step: where one predecessor is
    # the pixel visited before (the directions along an axis), two lines at once, and the
    # line's last pixel too (its other predecessor lies level with it)
    after, swap = same[0] or same[1], same[1]
    run = width == LANES and inner_n > 2
    o = 0
    while o < outer_n:
        pair = run and after and 0 < o < outer_n - 1
        outer = o if outer_step > 0 else outer_n - 1 - o
        slot = _slot(o, inner_n)  # this line's first pixel in ``lines``
        other = _slot(o - 1, inner_n)  # the previous line's
        # where the predecessors of the line's pixel 0 would lie in ``lines``
        line1 = (slot if same[0] else other) + along[0]
        line2 = (slot if same[1] else other) + along[1]
        i = 0
        while i < inner_n:
            if run and o > 0 and i == 1:  # pixels 1 .. inner_n - 2, or - 1 along an axis
                lines_now = (o, outer, line1, line2, outer + outer_step)
                course = (inner_step, pitch, inner_n, back, swap)
                _run(costs, lines, lows, totals, starts, lines_now, course, after, pair)
                i = inner_n if after else inner_n - 1
                continue
            inner = i if inner_step > 0 else inner_n - 1 - i
            p = outer * pitch[1] + inner * pitch[0]
            here, c = U(slot + inner), U(p * width)
            q1, q2, p1, p2 = U(line1 + inner), U(line2 + inner), p - back[0], p - back[1]
            i += 1
            if o == 0 or i == 1 or i == inner_n:  # a predecessor may lie outside the tile
                j1, j2 = inner + along[0], inner + along[1]
                in1 = 0 <= j1 < inner_n and (same[0] or o > 0)
                in2 = 0 <= j2 < inner_n and (same[1] or o > 0)
                if not (in1 or in2):
                    lows[here] = _path_start(costs, lines, totals, c, here * stride + U(1), width)
                    continue
                if not in1:  # one predecessor inside the tile: it counts twice
                    q1, p1 = q2, p2
                elif not in2:
                    q2, p2 = q1, p1
            o1 = _band_of(lines, q1 * stride, starts[p] - starts[p1], moved, stride)
            o2 = _band_of(lines, q2 * stride, starts[p] - starts[p2], moved + stride, stride)
            m1, m2, best, at = lows[q1], lows[q2], BIG, here * stride + U(1)
            for k in range(U(0), U(width), U(LANES)):
                step = path_step(
                    costs,
                    c + k,
                    lines,
                    at + k,
                    lines,
                    o1 + k,
                    lines,
                    o2 + k,
                    totals,
                    m1,
                    m2,
                    P1,
                    P2,
                )
                best = min(best, step)
            lows[here] = best
        o += 2 if pair else 1


SLOTS = 4
"""Lines of path costs ``_aggregate`` keeps, in a ring: the line before and the one or two
being visited."""


@numba.njit(cache=True, inline="always")
def _slot(o, n):
    """The first place in ``lines`` of the ``o``-th line visited, of ``n`` pixels."""
    return (o & (SLOTS - 1)) * n


@numba.njit(cache=True, inline="always")
def _run(costs, lines, lows, totals, starts, lines_now, course, after, pair):
    """The path costs of a line's pixels from pixel 1 on, whose predecessors lie inside
    the tile, by ``line_steps_across`` (pixels 1 .. n - 2) or, ``after`` (one predecessor
    the pixel visited before), by ``line_pair_after`` (pixels 1 .. n - 1, and the next
    line's 0 .. n - 1 too with ``pair``). ``lines_now``: the line's index in the visiting
    order and its place across the tile, where its pixel 0's predecessors would lie in
    ``lines``, the next line's place across the tile; ``course``: the inner visiting step,
    the flat steps along and across the lines, the pixels of a line, the predecessors'
    flat offsets back, whether the second predecessor is the pixel visited before
    (``swap``)."""
    o, outer, line1, line2, following = lines_now
    inner_step, pitch, n, back, swap = course
    slot, below = _slot(o, n), _slot(o + 1, n)  # this line's and the next one's
    inner = 1 if inner_step > 0 else n - 2
    step = 1 if inner_step > 0 else -1
    b1, b2 = (back[1], back[0]) if swap else back
    q1, q2 = (line2, line1) if swap else (line1, line2)
    p = outer * pitch[1] + inner * pitch[0]
    one = (slot + inner, q1 + inner, q2 + inner, step, p, step * pitch[0], b1, b2)
    if not after:
        line_steps_across(costs, lines, lows, totals, starts, one, n - 2, (P1, P2))
        return
    # the next line: its first predecessor in it, its second on this line
    two = (below + inner, below + inner - step, slot + inner, step) + (
        following * pitch[1] + inner * pitch[0],
        step * pitch[0],
        b1,
        b2,
    )
    counts = (n - 1, n - 1 if pair else 0)
    line_pair_after(costs, lines, lows, totals, starts, one, two, counts, (P1, P2))


U = numba.uint64
"""Offsets into the flat volumes are unsigned (no negative-index checks)."""
TWO = np.uint16(2)
"""Path costs are uint16 in half census bits."""


@numba.njit(cache=True, inline="always")
def _path_start(cost, lines, total, c, at, width):
    """The path cost of a pixel without predecessors (its census costs from cost[c], in
    half bits) written to lines[at ..] and added to total[c ..]; returns its least."""
    best = BIG
    for k in range(U(width)):
        v = TWO * cost[c + k]
        lines[at + k] = v
        total[c + k] += v
        best = min(best, v)
    return best


@numba.njit(cache=True, inline="always")
def _band_of(lines, at, shift, moved, size):
    """The offset in ``lines`` of a predecessor's padded band (``size`` values from
    ``at``) on the levels of a band starting ``shift`` levels above its own: ``at`` where
    the bands start together, otherwise ``moved``, where it is moved to (``_onto``)."""
    if shift == 0:
        return at
    _onto(lines, at, shift, moved, size)
    return moved


@numba.njit(cache=True, inline="always")
def _onto(lines, at, shift, moved, size):
    """A predecessor's padded band (``size`` values from lines[at], the two pads included)
    on the levels of a band starting ``shift`` levels above its own, written from
    lines[moved]: lines[moved + j] = lines[at + j + shift], ``BIG`` where that falls
    outside the predecessor's band."""
    lo, hi = max(0, -shift), min(np.int64(size), np.int64(size) - shift)
    for j in range(size):
        lines[moved + j] = BIG
    for j in range(lo, hi):
        lines[moved + U(j)] = lines[at + U(j + shift)]


@numba.njit(cache=True)
def _winners(total, cost, first, band, ok, ok_right, levels, out):
    """One row: the level of least summed cost per left pixel with a parabola through its
    neighbours, kept where the right-to-left minimum agrees within one level, the minimum
    is not on the edge of a band that stops short of [0, levels), is unique (``_unique``),
    its own census cost (``cost``, the row's volume) is at most ``MAX_COST`` and its right
    census window is free of no data (``ok_right``: the right row from the tile's first
    column; where it is not, the cost there was uninformative). Minima are found as the
    least of uint32 keys, the summed cost above the level (SIMD): ties go to the lowest
    level, and at a right pixel to the leftmost left pixel. The padding levels beyond
    ``band`` sum far more than any level of the band and never win."""
    w, width = total.shape
    best = np.zeros(w, np.int64)
    right_keys = np.full(w + levels + width, 0xFFFFFFFF, np.uint32)
    summed = total.ravel()
    # the pixels LANES apart in turn: the right keys a pixel lowers then seldom overlap
    # those of the pixel before, whose stores it would wait for (minima in any order)
    for x0 in range(LANES):
        for x in range(x0, w, LANES):
            if not ok[x]:
                continue
            key, level = np.uint32(0xFFFFFFFF), first[x]
            for k in range(0, width, LANES):
                at = U(x * width + k)
                found = winner_step(summed, at, U(k), U(level + k), right_keys, U(x + level + k))
                key = min(key, found)
            best[x] = key & 0xFFFF
    for x in range(w):
        top = best[x]
        d = first[x] + top
        if not ok[x] or abs(0xFFFF - (right_keys[x + d] & 0xFFFF) - d) > 1:
            continue
        if x + d >= ok_right.size or not ok_right[x + d]:
            continue
        if (top == 0 and d > 0) or (top == band - 1 and d < levels - 1):
            continue  # the minimum may lie beyond the band
        if not _unique(summed, x * width, width, top):
            continue
        if cost[x, top] > MAX_COST:
            continue
        offset = 0.0
        if 0 < top < band - 1:
            below, peak = np.float32(total[x, top - 1]), np.float32(total[x, top])
            above = np.float32(total[x, top + 1])
            curvature = below - 2.0 * peak + above
            if curvature > 0:
                offset = min(max(0.5 * (below - above) / curvature, -0.5), 0.5)
        out[x] = d + offset


@numba.njit(cache=True, inline="always")
def _unique(summed, at, width, top):
    """Whether a pixel's least summed cost (its ``width`` levels from summed[at], the least
    at ``top``) is below ``UNIQUENESS`` times the least of the levels more than one away."""
    second = np.uint16(0xFFFF)
    for k in range(0, width, LANES):
        second = min(second, least_apart(summed, U(at + k), U(k), U(top)))
    return np.float32(summed[at + top]) < UNIQUENESS * np.float32(second)
