"""The compiled NCC matcher against a plain numpy reference written from the definitions
(window means and deviations in float64, NCC = mean((L - mean_L)(R - mean_R)) /
(sigma_L sigma_R), first maximum over the levels, right-to-left winners, parabola, a best
score below 0 reported as 0 and no match), and against known shifts."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from numpy.lib.stride_tricks import sliding_window_view
from scipy.ndimage import gaussian_filter

from pipeline.errors import OhrcError
from pipeline.matching.ncc import MIN_DEVIATION, U, _level_mask, match, search_cells
from pipeline.matching.ncc_steps import pixel_levels

TIE = 1e-4
"""Decisions closer than this in score are left out of the exact comparison: float32
running sums and the float64 reference may order them differently."""


def windows(image: np.ndarray, r: int) -> np.ndarray:
    """All (2r+1)^2 windows (h - 2r, w - 2r, k, k), float64."""
    return sliding_window_view(image.astype(np.float64), (2 * r + 1, 2 * r + 1))


def reference(left, right, levels, r, min_score):
    """Disparity, score, and the smallest decision margin per left pixel, from the
    definitions. Windows leaving the image, touching NaN or flatter than MIN_DEVIATION
    have no statistics: their NCC is 0, and such left pixels take no part."""
    h, w = left.shape
    padded = np.full((h, w + levels - 1), np.nan)
    padded[:, : min(right.shape[1], padded.shape[1])] = right[:, : padded.shape[1]]
    wl, wr = windows(left, r), windows(padded, r)
    mean_l, mean_r = wl.mean(axis=(2, 3)), wr.mean(axis=(2, 3))
    dev_l, dev_r = wl.std(axis=(2, 3)), wr.std(axis=(2, 3))
    ok_l = np.isfinite(dev_l) & (dev_l > MIN_DEVIATION)
    ok_r = np.isfinite(dev_r) & (dev_r > MIN_DEVIATION)
    hh, ww = ok_l.shape
    cost = np.zeros((hh, ww, levels))
    for d in range(levels):
        cov = (
            (wl - mean_l[..., None, None]) * (wr[:, d : d + ww] - mean_r[:, d : d + ww, None, None])
        ).mean(axis=(2, 3))
        with np.errstate(invalid="ignore", divide="ignore"):
            ncc = cov / (dev_l * dev_r[:, d : d + ww])
        cost[..., d] = np.where(ok_l & ok_r[:, d : d + ww], ncc, 0.0)
    top = cost.argmax(axis=2)
    best = np.take_along_axis(cost, top[..., None], 2)[..., 0]
    ordered = np.sort(cost, axis=2)
    margin = ordered[..., -1] - ordered[..., -2]
    rl_level = np.zeros((hh, ww + levels - 1), int)
    rl_margin = np.full((hh, ww + levels - 1), np.inf)
    for j in range(ww + levels - 1):
        xs = np.arange(max(0, j - levels + 1), min(ww, j + 1))
        scores = np.where(ok_l[:, xs], cost[:, xs, j - xs], -np.inf)  # (hh, len(xs))
        winner = scores.argmax(axis=1)
        rl_level[:, j] = j - xs[winner]
        if len(xs) > 1:
            two = np.sort(scores, axis=1)[:, -2:]
            rl_margin[:, j] = two[:, 1] - two[:, 0]
    rows = np.arange(hh)[:, None]
    back = rl_level[rows, np.arange(ww) + top]
    consistent = np.abs(back - top) <= 1
    margin = np.minimum(margin, rl_margin[rows, np.arange(ww) + top])
    margin = np.minimum(margin, np.abs(best - min_score))
    best = np.maximum(best, 0.0)  # no match below 0: its score counts as 0
    valid = consistent & (best >= min_score) & (best > 0) & ok_l
    below = np.take_along_axis(cost, np.maximum(top - 1, 0)[..., None], 2)[..., 0]
    above = np.take_along_axis(cost, np.minimum(top + 1, levels - 1)[..., None], 2)[..., 0]
    curvature = below - 2 * best + above
    inner = (top > 0) & (top < levels - 1) & (curvature < 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        offset = np.where(inner, np.clip(0.5 * (below - above) / curvature, -0.5, 0.5), 0.0)
    disparity = np.full((h, w), np.nan)
    score = np.full((h, w), np.nan)
    margins = np.full((h, w), np.inf)
    disparity[r : h - r, r : w - r] = np.where(valid, top + offset, np.nan)
    score[r : h - r, r : w - r] = np.where(ok_l, best, np.nan)
    margins[r : h - r, r : w - r] = np.where(ok_l, margin, np.inf)
    return disparity, score, margins


def pair(seed: int, h: int = 44, w: int = 70, levels: int = 12, shift: float = 4.4):
    """A textured left image, the right one shifted by a smoothly varying disparity with
    noise, NaN holes in both and a flat patch in the left."""
    rng = np.random.default_rng(seed)
    width = w + levels + 8
    base = rng.random((h, width))
    base = (base + np.roll(base, 1, 1) + np.roll(base, 1, 0)) / 3  # some correlation
    cols = np.arange(width)[None, :] + (shift + np.sin(np.arange(h) / 7.0))[:, None]
    right = np.stack([np.interp(np.arange(width), np.arange(width), row) for row in base])
    left = np.stack([np.interp(c, np.arange(width), row) for c, row in zip(cols, base)])[:, :w]
    right = right + rng.normal(0, 0.03, right.shape)
    left[5:8, 20:23] = np.nan
    right[30:32, 40:44] = np.nan
    left[25:36, 50:62] = 0.4  # textureless
    return left.astype(np.float32), right.astype(np.float32), levels


@pytest.mark.parametrize("seed, radius", [(0, 3), (1, 2), (2, 4)])
def test_matcher_equals_the_numpy_reference(seed, radius):
    left, right, levels = pair(seed)
    fast = match(left, right, levels, radius, min_score=0.3)
    disparity, score, margins = reference(left, right, levels, radius, 0.3)
    clear = margins > TIE
    assert clear.mean() > 0.9  # near-ties are rare
    assert np.array_equal(np.isnan(fast.score), np.isnan(score))
    finite = np.isfinite(score)
    assert np.abs(fast.score[finite] - score[finite]).max() < 1e-4
    assert np.array_equal(np.isnan(fast.disparity[clear]), np.isnan(disparity[clear]))
    both = clear & np.isfinite(disparity)
    assert both.sum() > 0.6 * left.size
    assert np.abs(fast.disparity[both] - disparity[both]).max() < 1e-3


@numba.njit
def step_keys(scores, mask, scoring):
    """``pixel_levels`` on one pixel whose box sums are 1 and whose right statistics give
    back ``scores`` (a_r = scores, mean 0, inverse 1; the column sums stay 0): the
    returned left key and the right keys (from the lowest int32)."""
    n = scores.size
    column, right = np.zeros(2 * n, np.float32), np.zeros(2 * n, np.float32)
    box, out = np.ones(n, np.float32), np.zeros(n, np.float32)
    keys = np.full(n, np.int32(-(2**31)))
    places = (U(0), U(n), U(0), U(n), U(0), U(0))
    values = (np.float32(0), np.float32(0), np.float32(1), np.float32(0), np.float32(1))
    high = pixel_levels(
        column, right, box, scores, out, out, keys, places, values, mask, U(n), scoring
    )
    return high, keys


@pytest.mark.parametrize("levels", [8, 16, 64, 200])
def test_level_keys_order_scores_and_hold_levels(levels):
    """The vector step's keys: the right keys' order is the scores' (NCC in [-1, 1])
    wherever two scores differ by more than the dropped low bits and the higher is above 0
    (scores below 0 all count as 0), their low bits give back the level, and the left key
    gives back the first level of the highest score (``mask`` - level in the low bits)."""
    mask = int(_level_mask(levels))
    assert mask >= levels - 1 and (mask + 1) & mask == 0 and mask < max(2 * levels - 1, 1)
    rng = np.random.default_rng(levels)
    scores = rng.uniform(-1, 1, (max(4000 // levels, 8), levels)).astype(np.float32)
    scores[0, :4] = [-1.0, -0.0, 0.0, 1.0]
    scores[1, -2:] = scores[1].max() + 0.01  # a tie: the first level wins
    results = [step_keys(row, np.int32(mask), True) for row in scores]
    keys = np.array([k for _, k in results]).ravel()
    level = np.tile(np.arange(levels), len(scores))
    flat = scores.ravel()
    assert np.array_equal(keys & mask, level)
    assert np.all(keys[flat <= 0] >> mask.bit_length() == 0)
    order = np.argsort(flat, kind="stable")
    apart = (np.diff(flat[order]) > 2e-7 * 2 ** mask.bit_length()) & (flat[order][1:] > 0)
    assert apart.mean() > 0.4
    assert np.all(np.diff(keys[order])[apart] > 0)
    tops = np.array([mask - (high & mask) for high, _ in results])
    assert np.array_equal(tops, np.argmax(keys.reshape(scores.shape) >> mask.bit_length(), axis=1))
    assert tops[1] == levels - 2
    high, unchanged = step_keys(scores[0], np.int32(mask), False)
    assert high == 0 and np.all(unchanged == -(2**31))


def test_negative_lowest_score_is_refused():
    left, right, levels = pair(0)
    with pytest.raises(OhrcError, match="lowest score >= 0"):
        match(left, right, levels, 3, min_score=-0.2)


def test_bad_windows_give_no_match():
    left, right, levels = pair(3)
    result = match(left, right, levels, 3, min_score=0.3)
    assert np.isnan(result.disparity[2:11, 17:26]).all()  # touches the NaN hole
    assert np.isnan(result.score[28:33, 53:59]).all()  # inside the flat patch
    assert np.isnan(result.disparity[:3]).all() and np.isnan(result.disparity[:, -3:]).all()


def test_known_shift_is_recovered_to_a_tenth_of_a_pixel():
    """Smooth texture (correlation length ~2 px), where the NCC peak is close to a
    parabola; white noise would pull the sub-pixel estimate towards whole pixels."""
    base = gaussian_filter(np.random.default_rng(4).random((96, 300)), 1.5)
    shift = 7.3
    x = np.arange(300, dtype=np.float64)
    right = np.stack([np.interp(x, x, row) for row in base]).astype(np.float32)
    left = np.stack([np.interp(x[:256] + shift, x, row) for row in base]).astype(np.float32)
    result = match(left, right, 32, 4, min_score=0.5)
    valid = np.isfinite(result.disparity)
    assert valid.mean() > 0.8
    assert np.median(result.disparity[valid]) == pytest.approx(shift, abs=0.1)
    assert result.lr_consistent[valid].all()


def test_threads_do_not_change_the_result():
    left, right, levels = pair(5, h=300, w=90)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = match(left, right, levels, 3)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        many = match(left, right, levels, 3)
    finally:
        numba.set_num_threads(before)
    assert np.array_equal(one.disparity, many.disparity, equal_nan=True)
    assert np.array_equal(one.score, many.score, equal_nan=True)


def test_narrowed_cells_search_their_levels_only():
    """Cells searching levels around the match give the exhaustive result (to float32
    rounding: the running sums start elsewhere); cells whose levels stop short of it give
    no match at the edge of their range (only a rare secondary peak inside it)."""
    base = gaussian_filter(np.random.default_rng(6).random((80, 200)), 1.5)
    x = np.arange(200, dtype=np.float64)
    right = base.astype(np.float32)
    left = np.stack([np.interp(x[:160] + 9.4, x, row) for row in base]).astype(np.float32)
    exhaustive = match(left, right, 32, 4, 0.5)
    around = search_cells(80, 160, 4, 16, 32, np.array([[6]]), np.array([[8]]))
    narrowed = match(left, right, 32, 4, 0.5, around)
    both = np.isfinite(narrowed.disparity) & np.isfinite(exhaustive.disparity)
    assert both.sum() > 0.99 * np.isfinite(exhaustive.disparity).sum() > 0.8 * 72 * 152
    assert np.abs(narrowed.disparity[both] - exhaustive.disparity[both]).max() < 1e-3
    short = search_cells(80, 160, 4, 16, 32, np.array([[2]]), np.array([[5]]))
    cut = match(left, right, 32, 4, 0.5, short).disparity
    assert np.isnan(cut).mean() > 0.98
    assert np.all((cut[np.isfinite(cut)] >= 2.5) & (cut[np.isfinite(cut)] <= 5.5))
