"""The shadow-edge filter on closed-form disparity fields: a plane of disparities with a
shadow in the left or the right image, gross errors planted beside it."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.matching.shadow_edges import filter_shadow_edges, normalised_threshold, touches
from pipeline.stages.crop import normalise

RADIUS = 4
SIZE = 200


def _plane() -> np.ndarray:
    """Disparities of a tilted plane: 0.3 px per column, -0.2 px per row (levels)."""
    y, x = np.mgrid[0:SIZE, 0:SIZE]
    return (20.0 + 0.03 * x - 0.02 * y).astype(np.float32)


def _lit() -> np.ndarray:
    return np.full((SIZE, SIZE), 0.6, np.float32)


def test_gross_errors_beside_a_left_shadow_go_and_good_pixels_stay():
    disparity, left = _plane(), _lit()
    left[80:120, 80:120] = 0.0  # a cast shadow
    band = touches(left <= 0.05, RADIUS)
    truth = disparity.copy()
    rng = np.random.default_rng(3)
    rows, cols = np.nonzero(band)
    bad = rng.random(rows.size) < 0.2
    disparity[rows[bad], cols[bad]] += rng.choice([-15.0, 9.0, 30.0], bad.sum())
    out, figures = filter_shadow_edges(disparity, left, _lit(), 0.05, 0.05, RADIUS)
    assert np.isnan(out[rows[bad], cols[bad]]).all()  # every planted error removed
    good = band & np.isfinite(out)
    assert np.array_equal(out[good], truth[good])
    kept_band = good.sum() / (band.sum() - bad.sum())
    assert kept_band > 0.6  # the shadow's inner pixels lack lit support; its ring is kept
    assert np.array_equal(out[~band], truth[~band])  # unaffected pixels never change
    assert figures["shadow_edge_rejected_fraction"] > 0
    assert figures["shadow_fraction_left"] == pytest.approx(1600 / SIZE**2)


def test_an_island_of_matches_inside_a_shadow_is_rejected():
    disparity, left = _plane(), _lit()
    left[40:160, 40:160] = 0.0
    disparity[90:110, 90:110] += 12.0  # noise matches with high scores in the dark
    out, _ = filter_shadow_edges(disparity, left, _lit(), 0.05, 0.05, RADIUS)
    assert np.isnan(out[60:140, 60:140]).all()  # no lit pixel within reach: no support


def test_a_window_matched_onto_a_right_shadow_is_checked():
    disparity, right = _plane(), _lit()
    right[:, 120:130] = 0.0  # a shadow in the right image only (its columns x + d)
    truth = disparity.copy()
    rows, cols = np.mgrid[20:180:7, 40:80:7]  # sparse false matches locked onto its edge
    disparity[rows, cols] = 121.0 - cols
    out, figures = filter_shadow_edges(disparity, _lit(), right, 0.05, 0.05, RADIUS)
    assert np.isnan(out[rows, cols]).all()
    assert np.array_equal(out[40:60, 85:95], truth[40:60, 85:95])  # matched far from it
    assert figures["shadow_fraction_left"] == 0.0 and figures["shadow_edge_checked_fraction"] > 0


def test_the_threshold_in_normalised_units():
    # mean 80 DN, sigma 40 DN: 0 .. 1 spans 0 .. 160 DN, 5 % of the mean is 4 DN -> 0.025
    assert normalised_threshold({"mean_dn": 80.0, "sigma_dn": 40.0}) == pytest.approx(0.025)
    chip = np.random.default_rng(0).uniform(0, 200, (64, 64)).astype(np.float32)
    chip[:8] = 2.0  # a shadow at 2 DN
    mean, sigma = float(chip.mean()), float(chip.std())
    normalised = normalise(chip)
    threshold = normalised_threshold({"mean_dn": mean, "sigma_dn": sigma})
    dn = np.where(chip <= 0.05 * mean)
    assert (normalised[dn] <= threshold + 1e-6).all()
    assert (normalised[chip > 0.05 * mean + 1e-3] > threshold).all()


def test_shadows_stay_below_the_threshold_when_mean_minus_two_sigma_is_above_them():
    """Lit ground of 100..200 DN with a shadow at 1..3 DN: mean - 2 sigma (about 50 DN) lies
    above the shadow's 5 % of the mean; the shadow must still read as shadow and keep its
    texture (clipped at 0, it read as lit, textureless ground)."""
    rng = np.random.default_rng(1)
    chip = rng.uniform(100, 200, (64, 64)).astype(np.float32)
    chip[:4] = rng.uniform(1.0, 3.0, (4, 64))
    mean, sigma = float(chip.mean()), float(chip.std())
    assert mean - 2 * sigma > 0.05 * mean
    normalised = normalise(chip)
    threshold = normalised_threshold({"mean_dn": mean, "sigma_dn": sigma})
    assert threshold < 0
    assert (normalised[:4] <= threshold).all() and (normalised[4:] > threshold).all()
    assert np.corrcoef(normalised[:4].ravel(), chip[:4].ravel())[0, 1] > 0.999
