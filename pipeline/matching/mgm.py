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
pair at half resolution is matched first (``MAX_HALVINGS`` levels down at most, the
coarsest searched over its whole range); each pixel then searches only a band of
``BAND`` levels centred on its doubled coarse disparity (``band_starts``), and a
predecessor's path costs are moved onto the pixel's band, levels outside its own band
counting as unreachable. A minimum on the inner edge of a band is no match (the true one
may lie beyond), and at the finest level a pixel whose coarse pixel found no match finds
none either (its band, taken from the nearest coarse match, is a guess: on the stereo
benchmark's pair 60 % of such matches were more than a level off). On that pair the
valid pixels and those more than a level off (94.3 % and 4.3 %) are then those of the
exhaustive search (95.0 % and 4.4 %; 93.3 % and 3.5 % against 94.2 % and 3.8 % with the
uniqueness rule, 91.0 % and 2.4 % with the cost rule too). The work per pixel is that of
``BAND`` levels whatever the search range.

Path costs are uint16 in half census bits (L <= 2 * 24 + P2 = 96, S <= 8 * 96), so the
loops over a band's 16 levels are one SIMD register wide. Memory is bounded by tiles of
``TILE_ROWS`` rows (plus ``TILE_MARGIN`` rows on either side for the vertical paths to
settle, discarded): each tile holds its cost volume (uint8), the path cost of one
direction and S (uint16) over the columns where its rows hold left data (the no-data
frame around a turned chip costs nothing); tiles run in parallel threads.
"""

from __future__ import annotations

import cv2
import numba
import numpy as np
from scipy import ndimage

from pipeline.matching.pyramid import halve

CENSUS_RADIUS = 2
CENSUS_BITS = (2 * CENSUS_RADIUS + 1) ** 2 - 1
P1, P2 = np.uint16(8), np.uint16(48)
"""Path penalties (half census bits, the path costs' unit) for a change of one level and of
more than one level."""
TILE_ROWS, TILE_MARGIN = 128, 16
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
BIG = np.uint16(30000)
"""Path cost of the levels beyond a band (never chosen; path costs stay below 100)."""


def tile_bytes(width: int, band: int) -> int:
    """Bytes one tile's volumes take (cost, one direction's path cost and its least, sum,
    the bands' first levels) for a band of ``band`` levels a pixel."""
    rows = TILE_ROWS + 2 * TILE_MARGIN
    return rows * width * (band + 2 * (band + 2) + 2 + 2 * band + 4)


def mgm(left: np.ndarray, right: np.ndarray, levels: int) -> np.ndarray:
    """Disparity (float32 levels, left x matches right x + d; NaN where invalid) of a
    rectified pair (float32, NaN for no data); ``right`` is compared at columns
    x .. x + levels - 1 (columns beyond its width count as no data). Searched coarse to
    fine (``_search``); a pixel whose band was a guess has no match."""
    disparity, guessed = _search(left, right, levels, MAX_HALVINGS)
    disparity[guessed] = np.nan
    return disparity


def _search(
    left: np.ndarray, right: np.ndarray, levels: int, halvings: int
) -> tuple[np.ndarray, np.ndarray]:
    """The disparity (as ``mgm``) and where the pixel's band was a guess (bool): above
    ``2 * BAND`` levels, ``halvings`` > 0 and a large enough pair, the pair at half
    resolution is matched first (with one halving less) and each pixel then
    searches the ``BAND`` levels around its doubled coarse disparity, or around the
    nearest coarse match's where its coarse pixel found none (a guess: kept at the coarser
    levels, so that voids do not grow level by level)."""
    h, w = left.shape
    if levels > 2 * BAND and min(h, w) >= 2 * MIN_SIZE and halvings > 0:
        coarse, _ = _search(halve(left), halve(right), (levels + 1) // 2 + 1, halvings - 1)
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
    census_r, ok_r = census(right)
    disparity = np.full(left.shape, np.nan, np.float32)
    starts = np.arange(0, left.shape[0], TILE_ROWS)
    with numba.parallel_chunksize(1):
        _tiles(census_l, ok_l, census_r, ok_r, first, band, levels, starts, disparity)
    return disparity


def band_starts(coarse: np.ndarray, shape: tuple[int, int], levels: int) -> np.ndarray | None:
    """The first level (int32) of each full-resolution pixel's band of ``BAND`` levels:
    centred on the doubled coarse disparity (coarse levels, NaN where none; a 3 x 3
    median, pixels without one take their nearest coarse match's), within [0, levels);
    None when the coarse level matched nothing."""
    valid = np.isfinite(coarse)
    if not valid.any():
        return None
    nearest = ndimage.distance_transform_edt(~valid, return_distances=False, return_indices=True)
    filled = cv2.medianBlur(coarse[nearest[0], nearest[1]].astype(np.float32), 3)
    first = np.rint(_doubled(2 * filled, shape)) - BAND // 2
    return np.clip(first, 0, levels - BAND).astype(np.int32)


def _doubled(coarse: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A half-resolution array at full resolution ``shape``: each coarse pixel repeated
    over its 2 x 2 block, the last row and column repeated over an odd remainder."""
    full = np.repeat(np.repeat(coarse, 2, axis=0), 2, axis=1)
    h, w = shape
    return np.pad(full, ((0, h - full.shape[0]), (0, w - full.shape[1])), mode="edge")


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
    """Rows in parallel; within a row, one pass over its columns per neighbour (SIMD)."""
    h, w = image.shape
    for y in numba.prange(r, h - r):
        centre = image[y, r : w - r]
        code = np.zeros(w - 2 * r, np.uint32)
        finite = np.isfinite(centre)
        for i in range(-r, r + 1):
            for j in range(-r, r + 1):
                if i != 0 or j != 0:
                    row = image[y + i, r + j : w - r + j]
                    for x in range(w - 2 * r):
                        finite[x] &= np.isfinite(row[x])
                        code[x] = (code[x] << np.uint32(1)) | np.uint32(row[x] < centre[x])
        bits[y, r : w - r] = code
        ok[y, r : w - r] = finite


@numba.njit(cache=True, parallel=True)
def _tiles(census_l, ok_l, census_r, ok_r, first, band, levels, starts, disparity):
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
        starts_here = np.ascontiguousarray(first[top:bottom, lo:hi])
        cost = _costs(census_l, ok_l, census_r, ok_r, starts_here, band, top, lo)
        total = np.zeros(cost.shape, np.uint16)
        path = np.empty((bottom - top, hi - lo, band + 2), np.uint16)
        lowest = np.empty((bottom - top, hi - lo), np.uint16)
        for dx, dy in DIRECTIONS:
            _aggregate(cost, starts_here, path, lowest, total, dx, dy)
        for y in range(starts[t], min(starts[t] + TILE_ROWS, h)):
            i, out = y - top, disparity[y, lo:hi]
            _winners(total[i], cost[i], starts_here[i], ok_l[y, lo:hi], ok_r[y, lo:], levels, out)


@numba.njit(cache=True)
def _costs(census_l, ok_l, census_r, ok_r, first, band, top, lo):
    """The cost volume (rows, columns, band) of the tile whose pixel (0, 0) is the image's
    (top, lo): uint8 Hamming distances at the levels first[y, x] .. first[y, x] + band - 1,
    ``CENSUS_BITS // 2`` where either census window touches no data or the level reaches
    beyond the right row. The loop over the levels holds no branch (SIMD)."""
    wr = census_r.shape[1]
    rows, columns = first.shape
    cost = np.full((rows, columns, band), CENSUS_BITS // 2, np.uint8)
    half = np.uint8(CENSUS_BITS // 2)
    for i in range(rows):
        y = top + i
        codes, ok = census_r[y], ok_r[y]
        for k in range(columns):
            x = lo + k
            if not ok_l[y, x]:
                continue
            code, start = census_l[y, x], x + first[i, k]
            row = cost[i, k]
            for d in range(max(0, min(band, wr - start))):  # the levels inside the right row
                distance = _popcount(code ^ codes[start + d])
                row[d] = distance if ok[start + d] else half
    return cost


@numba.njit(cache=True, inline="always")
def _popcount(v):
    v = v - ((v >> np.uint32(1)) & np.uint32(0x55555555))
    v = (v & np.uint32(0x33333333)) + ((v >> np.uint32(2)) & np.uint32(0x33333333))
    v = (v + (v >> np.uint32(4))) & np.uint32(0x0F0F0F0F)
    return np.uint8((v * np.uint32(0x01010101)) >> np.uint32(24))


@numba.njit(cache=True, fastmath=True)
def _aggregate(cost, first, path, lowest, total, dx, dy):
    """Path costs along direction (dx, dy) with MGM's two predecessors p - r and p - r'
    (r' = (-dy, dx)), visited in an order where both come first, added to ``total``.
    ``path`` (rows, w, band + 2) holds each pixel's band padded by ``BIG`` on either side;
    ``first`` (rows, w) the level each band starts at."""
    rows, w, band = cost.shape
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
    path[:, :, band + 1] = BIG
    flat = (cost.ravel(), path.ravel(), lowest.ravel(), total.ravel(), first.ravel())
    work = (np.empty(band + 2, np.uint16), np.empty(band + 2, np.uint16))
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
            if in1 or in2:
                _pixel(flat, work, U(y * w + x), U(y1 * w + x1), U(y2 * w + x2), U(band))
            else:
                _path_start(flat, U(y * w + x), U(band))


U = numba.uint64
"""Offsets into the flat volumes are unsigned (no negative-index checks: SIMD loops)."""
U16, ONE, TWO = numba.uint16, np.uint16(1), np.uint16(2)
"""Path costs are uint16 in half census bits: SIMD loops over 16 levels at a time."""


@numba.njit(cache=True, fastmath=True, inline="always")
def _path_start(flat, p, n):
    """The path cost of pixel p without predecessors: its cost (flat pixel index p)."""
    cost, path, lowest, total, _ = flat
    here, c = p * (n + U(2)), p * n
    for d in range(n):
        path[here + d + U(1)] = TWO * cost[c + d]
        total[c + d] += TWO * cost[c + d]
    lowest[p] = _lowest(path, here, n)


@numba.njit(cache=True, fastmath=True, inline="always")
def _pixel(flat, work, p, q1, q2, n):
    """Pixel p's path cost from predecessors q1 and q2 (flat pixel indices). Their path
    costs are copied out first, moved onto p's band (``_onto``): the loop over the levels
    then reads and writes different arrays and compiles to SIMD."""
    cost, path, lowest, total, first = flat
    one, two = work
    here, c = p * (n + U(2)), p * n
    _onto(one, path, q1 * (n + U(2)), first[p] - first[q1], n)
    _onto(two, path, q2 * (n + U(2)), first[p] - first[q2], n)
    m1, m2 = lowest[q1], lowest[q2]
    far1, far2 = U16(m1 + P2), U16(m2 + P2)
    for d in range(n):  # one[d + 1] is level d, one[d] and one[d + 2] beside it
        t1 = min(min(one[d + U(1)], far1), U16(min(one[d], one[d + U(2)]) + P1))
        t2 = min(min(two[d + U(1)], far2), U16(min(two[d], two[d + U(2)]) + P1))
        v = U16(TWO * cost[c + d] + (U16(t1 - m1 + t2 - m2) >> ONE))
        path[here + d + U(1)] = v
        total[c + d] += v
    lowest[p] = _lowest(path, here, n)


@numba.njit(cache=True, inline="always")
def _onto(out, path, at, shift, n):
    """A predecessor's padded band (``path[at .. at + n + 1]``) on the levels of a band
    starting ``shift`` levels above its own: out[j] = path[at + j + shift], ``BIG`` where
    that falls outside the predecessor's band."""
    if shift == 0:
        for j in range(n + U(2)):
            out[j] = path[at + j]
        return
    size = np.int64(n) + 2
    lo, hi = max(0, -shift), min(size, size - shift)
    for j in range(n + U(2)):
        out[j] = BIG
    if lo >= hi:
        return
    source = at + U(lo + shift)
    for j in range(U(hi - lo)):
        out[U(lo) + j] = path[source + j]


@numba.njit(cache=True, inline="always")
def _lowest(path, at, n):
    """The least of path[at + 1 .. at + n]."""
    best = BIG
    for d in range(n):
        best = min(best, path[at + d + U(1)])
    return best


@numba.njit(cache=True)
def _winners(total, cost, first, ok, ok_right, levels, out):
    """One row: the level of least summed cost per left pixel with a parabola through its
    neighbours, kept where the right-to-left minimum agrees within one level, the minimum
    is not on the edge of a band that stops short of [0, levels), is unique (``_unique``),
    its own census cost (``cost``, the row's volume) is at most ``MAX_COST`` and its right
    census window is free of no data (``ok_right``: the right row from the tile's first
    column; where it is not, the cost there was uninformative)."""
    w, band = total.shape
    best = np.zeros(w, np.int64)
    rl_cost = np.full(w + levels, 65535, np.uint16)
    rl_level = np.zeros(w + levels, np.int64)
    for x in range(w):
        top = 0
        for k in range(band):
            v = total[x, k]
            if v < total[x, top]:
                top = k
            d = first[x] + k
            if ok[x] and v < rl_cost[x + d]:
                rl_cost[x + d] = v
                rl_level[x + d] = d
        best[x] = top
    for x in range(w):
        top = best[x]
        d = first[x] + top
        if not ok[x] or abs(rl_level[x + d] - d) > 1:
            continue
        if x + d >= ok_right.size or not ok_right[x + d]:
            continue
        if (top == 0 and d > 0) or (top == band - 1 and d < levels - 1):
            continue  # the minimum may lie beyond the band
        if not _unique(total[x], top):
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
def _unique(costs, top):
    """Whether the least summed cost (at ``top``) is below ``UNIQUENESS`` times the least
    of the levels more than one away from it."""
    second = np.float32(np.inf)
    for k in range(costs.size):
        if abs(k - top) > 1:
            second = min(second, np.float32(costs[k]))
    return np.float32(costs[top]) < UNIQUENESS * second
