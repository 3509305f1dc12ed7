"""More-global matching (MGM): census costs aggregated semi-globally over 8 directions.

Cost: the Hamming distance of the 5 x 5 census transforms (24 bits: neighbour darker than
the centre) of the left pixel x and the right pixel x + d, d in [0, levels); a census
window touching no data gives the uninformative cost ``CENSUS_BITS / 2`` at every level.
Aggregation: as in semi-global matching, a path cost L_r(p, d) is propagated along each of
8 directions r, penalising a change of one level by ``P1`` and larger changes by ``P2``;
MGM's recursion takes the mean of the terms from two already visited neighbours, p - r and
p - r' (r' the direction turned by +90 degrees), instead of p - r alone, so that every path
cost sees a 2-D neighbourhood and the streaks of plain SGM fade. The disparity is the
minimum over the levels of the sum S of the 8 path costs, with a parabola through S around
it, kept where the right-to-left minimum (over the left pixels x = j - d of each right
pixel j) agrees within one level.

Memory is bounded by tiles of ``TILE_ROWS`` rows (plus ``TILE_MARGIN`` rows on either side
for the vertical paths to settle, discarded): each tile holds its cost volume (uint8), the
path cost of one direction and S (float32) over the columns where its rows hold left data
(the no-data frame around a turned chip costs nothing), tiles run in parallel threads.
"""

from __future__ import annotations

import numba
import numpy as np

CENSUS_RADIUS = 2
CENSUS_BITS = (2 * CENSUS_RADIUS + 1) ** 2 - 1
P1, P2 = np.float32(4.0), np.float32(24.0)
"""Path penalties (census bits) for a change of one level and of more than one level."""
TILE_ROWS, TILE_MARGIN = 128, 16
DIRECTIONS = ((1, 0), (0, 1), (-1, 0), (0, -1), (1, 1), (-1, -1), (-1, 1), (1, -1))
"""The 8 directions r (dx, dy) along which the path costs propagate."""
BIG = np.float32(1e9)
"""Path cost of the padding levels -1 and ``levels`` (never chosen)."""


def tile_bytes(width: int, levels: int) -> int:
    """Bytes one tile's volumes take (cost, one direction's path cost, sum)."""
    rows = TILE_ROWS + 2 * TILE_MARGIN
    return rows * width * (levels + 4 * (levels + 2) + 4 * levels + 4)


def mgm(left: np.ndarray, right: np.ndarray, levels: int) -> np.ndarray:
    """Disparity (float32 levels, left x matches right x + d; NaN where invalid) of a
    rectified pair (float32, NaN for no data); ``right`` is compared at columns
    x .. x + levels - 1 (columns beyond its width count as no data)."""
    h, w = left.shape
    census_l, ok_l = census(left)
    census_r, ok_r = census(right)
    disparity = np.full((h, w), np.nan, np.float32)
    starts = np.arange(0, h, TILE_ROWS)
    with numba.parallel_chunksize(1):
        _tiles(census_l, ok_l, census_r, ok_r, levels, starts, disparity)
    return disparity


def census(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 5 x 5 census transform (uint32, bit set where a neighbour is darker than the
    centre) and whether the window is free of no data (bool)."""
    image = np.ascontiguousarray(image, np.float32)
    bits = np.zeros(image.shape, np.uint32)
    ok = np.zeros(image.shape, np.bool_)
    _census(image, CENSUS_RADIUS, bits, ok)
    return bits, ok


@numba.njit(cache=True, parallel=True)
def _census(image, r, bits, ok):
    h, w = image.shape
    for y in numba.prange(r, h - r):
        for x in range(r, w - r):
            centre = image[y, x]
            code = np.uint32(0)
            finite = np.isfinite(centre)
            for i in range(-r, r + 1):
                for j in range(-r, r + 1):
                    if i != 0 or j != 0:
                        v = image[y + i, x + j]
                        finite &= np.isfinite(v)
                        code = (code << np.uint32(1)) | np.uint32(v < centre)
            bits[y, x] = code
            ok[y, x] = finite


@numba.njit(cache=True, parallel=True)
def _tiles(census_l, ok_l, census_r, ok_r, levels, starts, disparity):
    h, w = census_l.shape
    for t in numba.prange(starts.size):
        top = max(starts[t] - TILE_MARGIN, 0)
        bottom = min(starts[t] + TILE_ROWS + TILE_MARGIN, h)
        lo, hi = w, 0  # the columns holding left data: the tile's width
        for y in range(top, bottom):
            for x in range(w):
                if ok_l[y, x]:
                    lo, hi = min(lo, x), max(hi, x + 1)
        if lo >= hi:
            continue
        cost = _costs(census_l, ok_l, census_r, ok_r, levels, top, bottom, lo, hi)
        total = np.zeros(cost.shape, np.float32)
        path = np.empty((bottom - top, hi - lo, levels + 2), np.float32)
        lowest = np.empty((bottom - top, hi - lo), np.float32)
        for dx, dy in DIRECTIONS:
            _aggregate(cost, path, lowest, total, dx, dy)
        for y in range(starts[t], min(starts[t] + TILE_ROWS, h)):
            _winners(total[y - top], ok_l[y, lo:hi], disparity[y, lo:hi])


@numba.njit(cache=True)
def _costs(census_l, ok_l, census_r, ok_r, levels, top, bottom, lo, hi):
    """The cost volume (rows, columns, levels) of rows top .. bottom - 1 and columns
    lo .. hi - 1, uint8 Hamming distances."""
    wr = census_r.shape[1]
    cost = np.empty((bottom - top, hi - lo, levels), np.uint8)
    half = np.uint8(CENSUS_BITS // 2)
    for y in range(top, bottom):
        for x in range(lo, hi):
            row = cost[y - top, x - lo]
            if not ok_l[y, x]:
                row[:] = half
                continue
            code = census_l[y, x]
            for d in range(levels):
                j = min(x + d, wr - 1)
                valid = x + d < wr and ok_r[y, j]
                row[d] = _popcount(code ^ census_r[y, j]) if valid else half
    return cost


@numba.njit(cache=True, inline="always")
def _popcount(v):
    v = v - ((v >> np.uint32(1)) & np.uint32(0x55555555))
    v = (v & np.uint32(0x33333333)) + ((v >> np.uint32(2)) & np.uint32(0x33333333))
    v = (v + (v >> np.uint32(4))) & np.uint32(0x0F0F0F0F)
    return np.uint8((v * np.uint32(0x01010101)) >> np.uint32(24))


@numba.njit(cache=True, fastmath=True)
def _aggregate(cost, path, lowest, total, dx, dy):
    """Path costs along direction (dx, dy) with MGM's two predecessors p - r and p - r'
    (r' = (-dy, dx)), visited in an order where both come first, added to ``total``.
    ``path`` (rows, w, levels + 2) holds the levels padded by ``BIG`` on either side."""
    rows, w, levels = cost.shape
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
    path[:, :, 0] = BIG
    path[:, :, levels + 1] = BIG
    flat = (cost.ravel(), path.ravel(), lowest.ravel(), total.ravel())
    work = (np.empty(levels + 2, np.float32), np.empty(levels + 2, np.float32))
    for o in range(outer_n):
        outer = o if outer_step > 0 else outer_n - 1 - o
        for i in range(inner_n):
            inner = i if inner_step > 0 else inner_n - 1 - i
            y, x = (inner, outer) if by_columns else (outer, inner)
            y1, x1, y2, x2 = y - ay, x - ax, y - by, x - bx
            in1 = 0 <= y1 < rows and 0 <= x1 < w
            in2 = 0 <= y2 < rows and 0 <= x2 < w
            if not in1:  # one predecessor inside the tile: it counts twice
                y1, x1 = y2, x2
            elif not in2:
                y2, x2 = y1, x1
            _pixel(flat, work, U(y * w + x), U(y1 * w + x1), U(y2 * w + x2), in1 or in2, U(levels))


U = numba.uint64
"""Offsets into the flat volumes are unsigned (no negative-index checks: SIMD loops)."""


@numba.njit(cache=True, fastmath=True, inline="always")
def _pixel(flat, work, p, q1, q2, linked, n):
    """Pixel p's path cost from predecessors q1 and q2 (flat pixel indices; the cost
    itself where ``linked`` is False). The predecessors' levels are copied out first: the
    loop over the levels then reads and writes different arrays and compiles to SIMD."""
    cost, path, lowest, total = flat
    one, two = work
    here, c = p * (n + 2), p * n
    if not linked:
        for d in range(n):
            path[here + d + U(1)] = np.float32(cost[c + d])
            total[c + d] += np.float32(cost[c + d])
        lowest[p] = _lowest(path, here, n)
        return
    for d in range(n + U(2)):
        one[d] = path[q1 * (n + 2) + d]
        two[d] = path[q2 * (n + 2) + d]
    m1, m2 = lowest[q1], lowest[q2]
    half = np.float32(0.5)
    for d in range(n):  # one[d + 1] is level d, one[d] and one[d + 2] beside it
        t1 = _min(_min(one[d + 1], m1 + P2), _min(one[d], one[d + 2]) + P1)
        t2 = _min(_min(two[d + 1], m2 + P2), _min(two[d], two[d + 2]) + P1)
        v = np.float32(cost[c + d]) + half * (t1 - m1 + t2 - m2)
        path[here + d + U(1)] = v
        total[c + d] += v
    lowest[p] = _lowest(path, here, n)


@numba.njit(cache=True, inline="always")
def _lowest(path, at, n):
    """The least of path[at + 1 .. at + n], over the int32 images of the floats: they are
    non-negative, so the integer order is theirs (an integer minimum compiles to SIMD)."""
    bits = path.view(np.int32)
    best = np.int32(2**31 - 1)
    for d in range(n):
        best = min(best, bits[at + d + U(1)])
    return np.int32(best).view(np.float32)


@numba.njit(cache=True, fastmath=True, inline="always")
def _min(a, b):
    """The lesser of two floats (the builtin ``min`` keeps the loops over the levels from
    compiling to SIMD code)."""
    return a if a < b else b


@numba.njit(cache=True)
def _winners(total, ok, out):
    """One row: the level of least summed cost per left pixel with a parabola through its
    neighbours, kept where the right-to-left minimum agrees within one level."""
    w, levels = total.shape
    best = np.zeros(w, np.int64)
    rl_cost = np.full(w + levels, np.inf, np.float32)
    rl_level = np.zeros(w + levels, np.int64)
    for x in range(w):
        top = 0
        for d in range(levels):
            v = total[x, d]
            if v < total[x, top]:
                top = d
            if ok[x] and v < rl_cost[x + d]:
                rl_cost[x + d] = v
                rl_level[x + d] = d
        best[x] = top
    for x in range(w):
        top = best[x]
        if not ok[x] or abs(rl_level[x + top] - top) > 1:
            continue
        offset = 0.0
        if 0 < top < levels - 1:
            below, peak, above = total[x, top - 1], total[x, top], total[x, top + 1]
            curvature = below - 2.0 * peak + above
            if curvature > 0:
                offset = min(max(0.5 * (below - above) / curvature, -0.5), 0.5)
        out[x] = top + offset
