"""The dense matchers behind ``dense_disparity`` on a rendered pair of known sub-pixel
disparity (tests/pipeline/stereo_support.py): accuracy, no pixel locking after the
sub-pixel step, the coarse-to-fine search against the exhaustive one, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import OhrcError
from pipeline.matching.dense import MATCHERS, dense_disparity
from pipeline.matching.ncc import cell_starts, match, search_cells
from pipeline.matching.pyramid import (
    CELL_COLUMNS,
    CELL_ROWS,
    EXHAUSTIVE_LEVELS,
    LANES,
    MARGIN,
    STEP,
    _cell_ranges,
    _cheaper_rows,
    coarse_to_fine,
    halve,
)
from tests.pipeline.stereo_support import fraction_histogram, nmad, rendered_pair

LEVELS = 32


@pytest.fixture(scope="module")
def pair():
    return rendered_pair(160, 256, LEVELS)


@pytest.fixture(scope="module")
def results(pair):
    left, right, _ = pair
    return {
        matcher: dense_disparity(
            left, right, LEVELS, matcher=matcher, radius=4, min_score=0.5, subpixel="lucas-kanade"
        )
        for matcher in MATCHERS
    }


@pytest.mark.parametrize(
    "matcher, max_nmad, max_gross",
    [("ncc", 0.08, 0.002), ("mgm", 0.08, 0.002), ("sgbm", 0.25, 0.02)],
)
def test_every_matcher_recovers_the_known_disparity(pair, results, matcher, max_nmad, max_gross):
    """NMAD (px) against the truth, and the share of errors beyond one level."""
    _, _, truth = pair
    disparity, score = results[matcher]
    error = disparity - truth
    valid = np.isfinite(disparity)
    assert valid.mean() > 0.85  # the border the windows cannot reach is the rest
    assert np.mean(np.abs(error[valid]) > 1) < max_gross
    assert nmad(error) < max_nmad
    assert abs(np.nanmedian(error)) < 0.03
    assert np.array_equal(np.isfinite(score) & valid, valid)


def test_the_sub_pixel_step_removes_pixel_locking(pair, results):
    """The truth's fractions are uniform; the parabola's are not, the refined ones are."""
    left, right, truth = pair
    assert np.abs(fraction_histogram(truth) - 1).max() < 0.03
    parabola = match(left, right, LEVELS, 4, 0.5).disparity
    assert np.abs(fraction_histogram(parabola) - 1).max() > 0.1
    for matcher in ("ncc", "mgm"):
        assert np.abs(fraction_histogram(results[matcher][0]) - 1).max() < 0.08
    assert nmad(results["ncc"][0] - truth) < nmad(parabola - truth)


@pytest.mark.parametrize("matcher", ["ncc", "mgm"])
def test_the_affine_window_beats_the_translation_step(pair, results, matcher):
    """``subpixel: affine`` on the same pair (its disparity slanted in every window): a
    third of the translation step's NMAD, the same pixels valid, no pixel locking."""
    left, right, truth = pair
    affine, _ = dense_disparity(
        left, right, LEVELS, matcher=matcher, radius=4, min_score=0.5, subpixel="affine"
    )
    translated = results[matcher][0]
    assert nmad(affine - truth) < min(0.025, 0.4 * nmad(translated - truth))
    assert np.isfinite(affine).sum() >= 0.999 * np.isfinite(translated).sum()
    assert np.abs(fraction_histogram(affine) - 1).max() < 0.05


def test_coarse_to_fine_finds_what_the_exhaustive_search_finds():
    levels = 96
    assert levels > EXHAUSTIVE_LEVELS
    left, right, truth = rendered_pair(256, 320, levels, seed=3)
    exhaustive = match(left, right, levels, 4, 0.5)
    narrowed = coarse_to_fine(left, right, levels, 4, 0.5)
    both = np.isfinite(exhaustive.disparity) & np.isfinite(narrowed.disparity)
    assert both.sum() > 0.98 * np.isfinite(exhaustive.disparity).sum()
    assert np.abs(narrowed.disparity[both] - exhaustive.disparity[both]).max() < 1e-3
    assert np.nanmax(np.abs(narrowed.disparity - truth)) < 1


def test_where_the_coarse_pass_finds_nothing_the_search_is_the_exhaustive_one():
    """The right image unrelated to the left (no match within the range at any level): the
    rows of cells that would all search every level become one sweep each, whose result
    is the exhaustive search's, bit for bit. Three cells a row and more: a row where a
    spurious coarse match narrows one cell still costs less as one sweep."""
    levels, width = 96, 3 * CELL_COLUMNS + 64
    left, _, _ = rendered_pair(256, width, levels, seed=3)
    _, right, _ = rendered_pair(256, width, levels, seed=4)
    exhaustive = match(left, right, levels, 4, 0.5)
    narrowed = coarse_to_fine(left, right, levels, 4, 0.5)
    assert np.array_equal(narrowed.disparity, exhaustive.disparity, equal_nan=True)
    assert np.array_equal(narrowed.lr_consistent, exhaustive.lr_consistent)


def test_a_row_of_cells_is_merged_only_where_one_sweep_scores_fewer_pixel_levels():
    """Cells 128 columns wide on a 512-column image (radius 4): a row of 8-level ranges
    stays as it is (about 4 x 142 x 8 pixel-levels against 504 x 11 for their union); a
    row of three cells searching 64 levels (each scoring 128 + 2 x 63 columns) becomes
    one cell over the row and levels 0 .. 63."""
    first = np.array([[10, 11, 12, 13], [0, 0, 0, 20]])
    count = np.array([[8, 8, 8, 8], [64, 64, 64, 8]])
    cells = _cheaper_rows(search_cells(136, 512, 4, 64, 128, first, count), 512, 4)
    assert cells.tolist() == [
        [4, 68, 4, 132, 10, 8],
        [4, 68, 132, 260, 11, 8],
        [4, 68, 260, 388, 12, 8],
        [4, 68, 388, 508, 13, 8],
        [68, 132, 4, 508, 0, 64],
    ]


@pytest.mark.parametrize("shape", [(700, 900), (130, 1000), (1000, 131), (300, 783), (911, 300)])
def test_cell_ranges_span_the_coarse_disparities_under_each_cell(shape):
    """Each cell's levels cover the doubled coarse disparities under its footprint (one
    coarse pixel wider on every side) with MARGIN to spare, in a multiple of LANES; a cell
    without any coarse match searches every level."""
    h, w = shape
    rng = np.random.default_rng(h)
    coarse = rng.uniform(0, 15, (h // STEP, w // STEP)).astype(np.float32)
    coarse[rng.random(coarse.shape) > 0.01] = np.nan
    first, count = _cell_ranges(coarse, h, w, 7, 64)
    ys, xs = cell_starts(h, w, 7, CELL_ROWS, CELL_COLUMNS)
    assert first.shape == count.shape == (ys.size, xs.size)
    for i, y in enumerate(ys):
        for j, x in enumerate(xs):
            under = coarse[
                max(y // STEP - 1, 0) : -(-min(y + CELL_ROWS, h) // STEP) + 1,
                max(x // STEP - 1, 0) : -(-min(x + CELL_COLUMNS, w) // STEP) + 1,
            ]
            if not np.isfinite(under).any():
                assert (first[i, j], count[i, j]) == (0, 64)
                continue
            low = max(np.floor(STEP * np.nanmin(under)) - MARGIN, 0)
            high = min(np.ceil(STEP * np.nanmax(under)) + MARGIN, 63)
            assert first[i, j] <= low and first[i, j] + count[i, j] - 1 >= high
            assert count[i, j] % LANES == 0 and count[i, j] - LANES < high - low + 1


def test_halving_takes_the_means_of_2_x_2_blocks_and_no_data_from_any_of_them():
    image = np.arange(35, dtype=np.float32).reshape(5, 7)  # the odd last row, column dropped
    image[0, 1] = np.nan
    half = halve(image)
    assert half.shape == (2, 3) and half.dtype == np.float32
    assert np.isnan(half[0, 0]) and np.isfinite(half).sum() == 5
    assert half[0, 1] == (2 + 3 + 9 + 10) / 4 and half[1, 2] == (18 + 19 + 25 + 26) / 4


def test_an_unknown_matcher_is_refused(pair):
    left, right, _ = pair
    with pytest.raises(OhrcError, match="unknown matcher 'census': choose one of ncc, mgm"):
        dense_disparity(
            left, right, LEVELS, matcher="census", radius=4, min_score=0.5, subpixel="parabola"
        )
