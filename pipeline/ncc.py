"""Normalised cross-correlation block matching along rows (compiled with numba).

For rectified images L and R and every left pixel (row y, column x), the disparity d in
[0, levels) maximising the NCC of the (2r+1)^2 windows around L[y, x] and R[y, x + d] is
found in one sweep over d: per level, a product image is box-filtered with running sums,
the NCC formed from precomputed window means and deviations, and the winners updated for
both images at once (left-to-right and right-to-left), with the scores on either side of
each left winner kept for the sub-pixel parabola. Windows touching the image border or a
no-data (NaN) pixel give no match.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

MIN_DEVIATION = 1e-4
"""Windows whose standard deviation is below this (normalised units) are textureless."""


@dataclass(frozen=True)
class MatchResult:
    """Sub-pixel disparity (NaN where invalid), its NCC score, and the validity reasons."""

    disparity: np.ndarray  # float32 (H, W), in [0, levels)
    score: np.ndarray  # float32 (H, W)
    lr_consistent: np.ndarray  # bool (H, W)


def window_stats(image: np.ndarray, radius: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation of every (2r+1)^2 window (NaN where it leaves the image
    or touches a NaN pixel), from integral images in float64."""
    valid = np.isfinite(image)
    filled = np.where(valid, image, 0.0).astype(np.float64)
    n = (2 * radius + 1) ** 2
    s1, s2, count = (_box_sum(a, radius) for a in (filled, filled * filled, valid.astype(float)))
    mean = s1 / n
    deviation = np.sqrt(np.maximum(s2 / n - mean * mean, 0.0))
    bad = count < n - 0.5
    return (np.where(bad, np.nan, mean).astype(np.float32),
            np.where(bad, np.nan, deviation).astype(np.float32))


def _box_sum(a: np.ndarray, r: int) -> np.ndarray:
    """Sum over the (2r+1)^2 window centred on each pixel; NaN where it leaves the image."""
    h, w = a.shape
    integral = np.zeros((h + 1, w + 1))
    integral[1:, 1:] = a.cumsum(0).cumsum(1)
    out = np.full((h, w), np.nan)
    k = 2 * r + 1
    if h >= k and w >= k:
        out[r:h - r, r:w - r] = (integral[k:, k:] - integral[:-k, k:] - integral[k:, :-k]
                                 + integral[:-k, :-k])
    return out


BLOCK_ROWS = 64
"""Rows swept by one thread from one set of running sums (its start costs 2r + 1 rows)."""


def match(left: np.ndarray, right: np.ndarray, levels: int, radius: int,
          min_score: float = 0.5) -> MatchResult:
    """Best disparity per left pixel over [0, levels): the right image is compared at
    columns x .. x + levels - 1 (columns beyond its width count as no data). Sub-pixel by a
    parabola through the three scores around the peak; invalid where the score is below
    ``min_score`` or the right-to-left winner differs by more than one level."""
    h, w = left.shape
    padded = np.full((h, w + levels + 2 * radius), np.nan, np.float32)
    padded[:, :min(right.shape[1], padded.shape[1])] = right[:, :padded.shape[1]]
    mean_l, dev_l = window_stats(left, radius)
    mean_r, dev_r = window_stats(padded, radius)
    inv_l, inv_r = (np.divide(1.0, dev, out=np.zeros_like(dev), where=dev > MIN_DEVIATION)
                    for dev in (dev_l, dev_r))
    mean_l, mean_r = (np.nan_to_num(m).astype(np.float32) for m in (mean_l, mean_r))
    disparity, score, consistent = _sweep(
        np.nan_to_num(left).astype(np.float32), np.nan_to_num(padded).astype(np.float32),
        mean_l, inv_l, mean_r, inv_r, levels, radius)
    valid = consistent & (score >= min_score) & (inv_l > 0)
    return MatchResult(np.where(valid, disparity, np.nan).astype(np.float32),
                       score.astype(np.float32), consistent)


@numba.njit(cache=True, parallel=True, fastmath=True)
def _sweep(left, right, mean_l, inv_l, mean_r, inv_r, levels, r):
    """Running sums laid out [column, level] so every inner loop runs over the levels."""
    h, w = left.shape
    k = 2 * r + 1
    scale = np.float32(1.0 / (k * k))
    disparity = np.full((h, w), np.nan, np.float32)
    best_score = np.full((h, w), -2.0, np.float32)
    best_level = np.zeros((h, w), np.int32)
    n_blocks = (h - 2 * r + BLOCK_ROWS - 1) // BLOCK_ROWS
    for block in numba.prange(n_blocks):
        y0 = r + block * BLOCK_ROWS
        y1 = min(y0 + BLOCK_ROWS, h - r)
        column = np.zeros((w, levels), np.float32)
        box = np.zeros(levels, np.float32)
        ncc = np.zeros(levels, np.float32)
        rl_score = np.zeros(w + levels, np.float32)
        rl_level = np.zeros(w + levels, np.int32)
        zeros = np.zeros(levels, np.float32)
        for y in range(y0 - r, y0 + r):
            _add_row(column, left[y], right[y], np.float32(1.0))
        for y in range(y0, y1):
            _add_row(column, left[y + r], right[y + r], np.float32(1.0))
            if y > y0:
                _add_row(column, left[y - r - 1], right[y - r - 1], np.float32(-1.0))
            rl_score[:] = -2.0
            box[:] = 0.0
            for x in range(k - 1):
                row = column[x]
                for d in range(levels):
                    box[d] += row[d]
            for x in range(r, w - r):
                plus = column[x + r]
                minus = column[x - r - 1] if x > r else zeros
                ml, il = mean_l[y, x], inv_l[y, x]
                mr, ir = mean_r[y, x:x + levels], inv_r[y, x:x + levels]
                for d in range(levels):
                    box[d] += plus[d] - minus[d]
                    ncc[d] = (box[d] * scale - ml * mr[d]) * il * ir[d]
                top = 0
                value = ncc[0]
                for d in range(1, levels):
                    if ncc[d] > value:
                        value = ncc[d]
                        top = d
                best_score[y, x] = value
                best_level[y, x] = top
                offset = 0.0
                if 0 < top < levels - 1:
                    curvature = ncc[top - 1] - 2.0 * value + ncc[top + 1]
                    if curvature < 0:
                        offset = min(max(0.5 * (ncc[top - 1] - ncc[top + 1]) / curvature,
                                         -0.5), 0.5)
                disparity[y, x] = top + offset
                rs, rv = rl_score[x:x + levels], rl_level[x:x + levels]
                for d in range(levels):
                    better = ncc[d] > rs[d]
                    rs[d] = ncc[d] if better else rs[d]
                    rv[d] = d if better else rv[d]
            for x in range(r, w - r):  # left-right check against the right image's winners
                back = rl_level[x + best_level[y, x]]
                best_level[y, x] = abs(back - best_level[y, x])
    consistent = best_level <= 1
    return disparity, best_score, consistent


@numba.njit(cache=True, fastmath=True)
def _add_row(column, left_row, right_row, sign):
    """column[x, d] += sign * left[x] * right[x + d] for every column and level."""
    w, levels = column.shape
    for x in range(w):
        value = sign * left_row[x]
        for d in range(levels):
            column[x, d] += value * right_row[x + d]
