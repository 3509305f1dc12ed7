"""The parallel gridding kernel against the definition (brute-force distances in numpy) and
closed forms, and its independence of the number of threads."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from affine import Affine

from pipeline.geometry.gridding import grid_for, splat


def brute_force(x, y, values, transform, shape, radius):
    """Sums, weights and counts from every point-to-cell-centre distance."""
    rows, cols = np.mgrid[0 : shape[0], 0 : shape[1]]
    cx, cy = transform * (cols.ravel() + 0.5, rows.ravel() + 0.5)
    distance = np.hypot(cx[:, None] - x[None, :], cy[:, None] - y[None, :])  # (cells, points)
    near = distance <= radius
    weight = np.where(near, 1.0 / np.maximum(distance, 0.05 * transform.a), 0.0)
    sums = (weight @ values).reshape(*shape, values.shape[1])
    return sums, weight.sum(axis=1).reshape(shape), near.sum(axis=1).reshape(shape)


@pytest.mark.parametrize("radius_postings", [1.5, 1.0, 2.7])
def test_splat_equals_the_definition(radius_postings):
    rng = np.random.default_rng(int(radius_postings * 10))
    x, y = rng.uniform(0, 12, 600), rng.uniform(-3, 9, 600)
    values = rng.normal(size=(600, 3))
    transform, shape = grid_for(x, y, 0.5)
    radius = radius_postings * 0.5
    got = splat(x, y, values, transform, shape, radius)
    want = brute_force(x, y, values, transform, shape, radius)
    assert np.array_equal(got[2], want[2])
    np.testing.assert_allclose(got[1], want[1], rtol=1e-12)
    np.testing.assert_allclose(got[0], want[0], rtol=1e-10, atol=1e-10)


def test_one_point_on_a_cell_centre():
    """Radius 1.5 postings: the cell itself (weight capped at 1 / 0.05 posting), its four
    neighbours at one posting and the four diagonal ones at sqrt(2); none at two."""
    transform = Affine(0.25, 0, 0.0, 0, -0.25, 2.5)
    sums, weights, counts = splat(
        np.array([1.125]), np.array([1.375]), np.array([[2.0]]), transform, (10, 10), 0.375
    )
    row, col = 4, 4
    assert counts.sum() == 9 and counts[row - 1 : row + 2, col - 1 : col + 2].all()
    assert weights[row, col] == pytest.approx(1 / (0.05 * 0.25))
    assert weights[row, col + 1] == pytest.approx(1 / 0.25)
    assert weights[row + 1, col + 1] == pytest.approx(1 / (np.sqrt(2) * 0.25))
    np.testing.assert_allclose(sums[..., 0], 2.0 * weights)


def test_a_plane_sampled_symmetrically_is_reproduced():
    """Points on the cell corners of a plane: every inner cell's neighbourhood is symmetric,
    so its inverse-distance mean is the plane's height at its centre."""
    posting = 0.5
    gx, gy = np.meshgrid(np.arange(0, 21) * posting, np.arange(0, 21) * posting)
    x, y = gx.ravel(), gy.ravel()
    height = 3.0 + 0.2 * x - 0.7 * y
    transform = Affine(posting, 0, 0.0, 0, -posting, 10.0)
    sums, weights, _ = splat(x, y, height[:, None], transform, (20, 20), 1.6 * posting)
    rows, cols = np.mgrid[2:18, 2:18]
    cx, cy = transform * (cols + 0.5, rows + 0.5)
    np.testing.assert_allclose(
        sums[2:18, 2:18, 0] / weights[2:18, 2:18], 3.0 + 0.2 * cx - 0.7 * cy, atol=1e-9
    )


def test_splat_does_not_depend_on_the_threads():
    rng = np.random.default_rng(7)
    x, y = rng.uniform(0, 200, 200_000), rng.uniform(0, 150, 200_000)
    values = rng.normal(size=(200_000, 2))
    transform, shape = grid_for(x, y, 0.25)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = splat(x, y, values, transform, shape, 0.375)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        many = splat(x, y, values, transform, shape, 0.375)
    finally:
        numba.set_num_threads(before)
    for a, b in zip(one, many):
        assert np.array_equal(a, b)
