"""MGM on a rendered pair (before the sub-pixel step), its handling of no data, its
coarse-to-fine search against the exhaustive one, and its memory: bounded by its tiles,
not by the image's cost volume."""

from __future__ import annotations

import json
import subprocess
import sys

import numba
import numpy as np
from scipy import ndimage

from pipeline.matching.mgm import (
    BAND,
    TILE_ROWS,
    _data_columns,
    _doubled,
    match_bands,
    mgm,
    nearest_filled,
    tile_bytes,
)
from tests.pipeline.stereo_support import nmad, rendered_pair


def test_mgm_recovers_the_known_disparity_and_skips_no_data():
    left, right, truth = rendered_pair(128, 200, 24, seed=2)
    left[60:70, 80:90] = np.nan
    disparity = mgm(left, right, 24)
    valid = np.isfinite(disparity)
    assert valid.mean() > 0.85
    assert np.isnan(disparity[60:70, 80:90]).all()
    error = disparity - truth
    assert np.mean(np.abs(error[valid]) > 1) < 0.005
    assert nmad(error) < 0.3  # the parabola on the summed costs: pixel-locked


def test_the_coarse_to_fine_search_finds_what_the_exhaustive_one_finds():
    """96 levels: the pair is matched at half resolution first, then each pixel searches 16
    levels; the exhaustive search over all 96 is the reference."""
    levels = 96
    left, right, truth = rendered_pair(256, 320, levels, seed=3)
    banded = mgm(left, right, levels)
    exhaustive = match_bands(left, right, levels, np.zeros(left.shape, np.int32), levels)
    both = np.isfinite(banded) & np.isfinite(exhaustive)
    assert both.mean() > 0.85
    assert np.mean(np.abs(banded[both] - exhaustive[both]) < 1e-3) > 0.97
    error = banded - truth
    assert np.mean(np.abs(error[np.isfinite(banded)]) > 1) < 0.005
    assert abs(nmad(error) - nmad(exhaustive - truth)) < 0.01


def test_disparities_at_the_top_of_the_range_survive_the_pyramid():
    """48 levels, searched at half resolution over 24 and at a quarter over 12: where the
    truth lies in the range's top 6 levels, the coarse-to-fine search finds what the
    exhaustive one finds there (the bands' edge rule costs some pixels, never a level)."""
    levels = 48
    left, right, truth = rendered_pair(256, 320, 64, seed=6)  # the truth up to 46.3 levels
    right = right[:, : left.shape[1] + levels]
    banded = mgm(left, right, levels)
    exhaustive = match_bands(left, right, levels, np.zeros(left.shape, np.int32), levels)
    top = truth > levels - 6
    assert top.mean() > 0.08
    assert np.isfinite(banded[top]).mean() > 0.8 * np.isfinite(exhaustive[top]).mean()
    error = (banded - truth)[top]
    assert np.mean(np.abs(error[np.isfinite(error)]) > 1) == 0
    assert abs(nmad(error) - nmad((exhaustive - truth)[top])) < 0.01


def test_bands_of_their_own_per_pixel_find_the_exhaustive_match():
    """Each pixel's band of 16 levels starts somewhere from 11 to 5 levels below the truth:
    neighbours' bands differ, so every predecessor's path costs are moved between bands."""
    levels = 64
    left, right, truth = rendered_pair(128, 200, levels, seed=4)
    jitter = np.random.default_rng(5).integers(-3, 4, truth.shape)
    first = (np.floor(truth) - BAND // 2 + jitter).astype(np.int32)
    banded = match_bands(left, right, levels, first, BAND)
    exhaustive = match_bands(left, right, levels, np.zeros(left.shape, np.int32), levels)
    both = np.isfinite(banded) & np.isfinite(exhaustive)
    assert both.mean() > 0.8
    assert np.mean(np.abs(banded[both] - exhaustive[both]) < 0.05) > 0.95
    assert nmad(banded - truth) < 0.3


def test_a_void_takes_the_value_of_a_valid_pixel_at_the_least_distance():
    """Scattered voids and a large hole: each void's value is that of a valid pixel whose
    distance is the exact Euclidean least distance (scipy's exact transform)."""
    rng = np.random.default_rng(8)
    values = rng.random((300, 280)).astype(np.float32)
    valid = rng.random(values.shape) > 0.05
    valid[40:110, 60:150] = False
    filled = nearest_filled(values, valid)
    np.testing.assert_array_equal(filled[valid], values[valid])
    least = ndimage.distance_transform_edt(~valid)
    rows, cols = np.nonzero(valid)
    voids = np.transpose(np.nonzero(~valid))
    for y, x in voids[rng.choice(len(voids), 400, replace=False)]:
        sources = values[rows, cols] == filled[y, x]
        distance = np.hypot(rows[sources] - y, cols[sources] - x).min()
        assert distance <= least[y, x] + 1e-9


def test_an_ambiguous_match_is_no_match():
    """A texture repeating every 8 columns: levels 5, 13 and 21 fit equally well, and the
    matcher must not pick one (the left-right check and the uniqueness rule both refuse
    such ties; a random texture matches 85 % of its pixels, the first test)."""
    rng = np.random.default_rng(6)
    period = rng.random((96, 8)).astype(np.float32)
    right = np.tile(period, (1, 16))[:, :120]
    left = np.ascontiguousarray(right[:, 5:101])
    disparity = mgm(left, right, 24)
    assert np.isfinite(disparity).mean() < 0.02


MEMORY_PROBE = """
import json, sys
import numpy as np
from pipeline.matching.mgm import mgm

def status(field):
    with open("/proc/self/status") as stream:
        line = next(line for line in stream if line.startswith(field + ":"))
    return int(line.split()[1]) * 1024

h, w, levels = (int(v) for v in sys.argv[1:])
rng = np.random.default_rng(0)
mgm(rng.random((64, 64), np.float32), rng.random((64, 64 + levels), np.float32), levels)
left = rng.random((h, w), np.float32)
right = rng.random((h, w + levels), np.float32)
with open("/proc/self/clear_refs", "w") as stream:
    stream.write("5")  # the peak resident size starts again from the current one
before = status("VmRSS")
mgm(left, right, levels)
print(json.dumps({"growth": status("VmHWM") - before}))
"""


def test_threads_share_the_tiles_without_changing_the_result():
    """Four tiles a thread at most: each thread reuses its own arrays (``tile_space``),
    tile after tile, whatever number of threads runs them."""
    left, right, _ = rendered_pair(2 * TILE_ROWS + 40, 700, 40, seed=8)
    left[300:, :200] = np.nan
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = mgm(left, right, 40)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        many = mgm(left, right, 40)
    finally:
        numba.set_num_threads(before)
    assert np.isfinite(one).mean() > 0.6
    assert np.array_equal(one, many, equal_nan=True)


def test_mgm_memory_is_bounded_by_its_tiles():
    """A pair of 16 tiles at 64 levels: the whole image's cost, path and sum volumes over
    every level would take many times what two tiles of 16-level bands at a time (two
    threads) and the per-pixel arrays of the three pyramid levels take. The peak resident
    size is reset before the call (the compiler's own peak comes before it)."""
    h, w, levels = 16 * TILE_ROWS, 512, 64
    whole = h * w * (levels + 2 * (levels + 2) + 2 * levels)
    out = subprocess.run(
        [sys.executable, "-c", MEMORY_PROBE, str(h), str(w), str(levels)],
        capture_output=True,
        text=True,
        check=True,
        env={"NUMBA_NUM_THREADS": "2", "PYTHONPATH": ".", "PATH": "/usr/bin"},
    )
    growth = json.loads(out.stdout.strip().splitlines()[-1])["growth"]
    # census codes and flags of both images, disparity, bands' starts, the nearest coarse
    # matches' indices; the coarser levels add a third
    per_pixel = h * w * (2 * (4 + 1) + 4 + 4 + 8) * 4 / 3
    assert growth < 2 * tile_bytes(w, BAND) + per_pixel + 40e6
    assert growth < whole / 4


def test_a_coarse_level_doubles_onto_the_finer_one_as_numpy_repeats_it():
    rng = np.random.default_rng(5)
    for shape in ((9, 12), (8, 13), (11, 11), (10, 14)):
        coarse_shape = (shape[0] // 2, shape[1] // 2)
        values = rng.random(coarse_shape)
        for coarse in (values.astype(np.float32), (values * 9).astype(np.int32), values < 0.5):
            full = np.repeat(np.repeat(coarse, 2, axis=0), 2, axis=1)
            pad = ((0, shape[0] - full.shape[0]), (0, shape[1] - full.shape[1]))
            doubled = _doubled(coarse, shape)
            assert doubled.dtype == coarse.dtype
            np.testing.assert_array_equal(doubled, np.pad(full, pad, mode="edge"))


def test_a_tile_spans_the_columns_where_its_rows_hold_data():
    """The first and last column with data in any row of a window, as numpy finds them, on
    masks with empty rows, a turned chip's no-data corners and no data at all."""
    rng = np.random.default_rng(6)
    yy, xx = np.mgrid[0:40, 0:60]
    masks = [
        rng.random((40, 60)) < 0.02,
        (yy + xx > 30) & (xx - yy < 35),
        np.zeros((40, 60), bool),
        np.ones((40, 60), bool),
    ]
    masks[0][5:9] = False
    for ok in masks:
        for top, bottom, start, stop in ((0, 40, 0, 60), (3, 17, 11, 50), (20, 21, 7, 8)):
            columns = np.flatnonzero(ok[top:bottom, start:stop].any(axis=0)) + start
            lo, hi = _data_columns(ok, top, bottom, start, stop)
            if columns.size:
                assert (lo, hi) == (columns[0], columns[-1] + 1)
            else:
                assert lo >= hi
