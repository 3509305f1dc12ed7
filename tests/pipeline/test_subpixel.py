"""The Lucas-Kanade sub-pixel steps (translation; affine-adaptive window) against the known
disparity of a rendered pair (a plane and a sinusoid: slanted within every window), and
their refusals (no data in a window, a start too far from the match)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.matching.subpixel import MAX_STEP, refine, refine_affine
from tests.pipeline.stereo_support import rendered_pair


@pytest.fixture(scope="module")
def pair():
    return rendered_pair(96, 200, 24, seed=5)


def test_the_step_lands_near_the_truth_from_a_rough_start(pair):
    """Starts up to 0.3 levels off, as a matcher's estimate can be: one step takes the
    median error from 0.15 to a fraction of it, the fit's own noise included."""
    left, right, truth = pair
    offset = np.random.default_rng(0).uniform(-0.3, 0.3, truth.shape)
    refined = refine(left, right, (truth + offset).astype(np.float32), 4)
    valid = np.isfinite(refined)
    assert valid[8:-8, 8:-8].mean() > 0.99
    error = np.abs(refined - truth)[valid]
    assert np.median(error) < 0.3 * np.median(np.abs(offset[valid]))
    assert np.percentile(error, 99) < 0.2


def test_the_affine_window_follows_the_slant(pair):
    """From the same rough starts the affine-adaptive fit, which models the disparity's
    slope within the window (0.05 level per column, up to 0.09 per row here), errs a third
    as much as the translation step."""
    left, right, truth = pair
    offset = np.random.default_rng(0).uniform(-0.3, 0.3, truth.shape)
    start = (truth + offset).astype(np.float32)
    errors = {f: f(left, right, start, 4) - truth for f in (refine, refine_affine)}
    affine = errors[refine_affine]
    valid = np.isfinite(affine)
    assert valid[8:-8, 8:-8].mean() > 0.99
    assert np.median(np.abs(affine[valid])) < 0.4 * np.nanmedian(np.abs(errors[refine]))
    assert np.percentile(np.abs(affine[valid]), 99) < 0.08


@pytest.mark.parametrize("step", [refine, refine_affine])
def test_no_data_and_far_starts_give_no_disparity(pair, step):
    left, right, truth = pair
    left = left.copy()
    left[40:44, 100:104] = np.nan
    start = truth.astype(np.float32)
    start[10, 50] += MAX_STEP + 2.0  # the fit cannot come back from three levels off
    refined = step(left, right, start, 4)
    assert np.isnan(refined[36:48, 96:108]).all()  # every window touching the hole
    assert np.isfinite(refined[30, 90])
    assert np.isnan(refined[10, 50])
    assert np.isnan(refined[:4]).all() and np.isnan(refined[:, -4:]).all()
