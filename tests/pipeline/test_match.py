"""SIFT tie points on a pair related by a known shift, their balance over the grid, and the
refusal of textureless chips."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from pipeline.errors import OhrcError
from pipeline.stages.match import GRID, MIN_MATCHES, tie_points

SHIFT = (7.3, -3.1)  # right = left moved by (x, y) pixels


@pytest.fixture(scope="module")
def pair() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(11)
    texture = gaussian_filter(rng.normal(size=(512, 512)), 2.0)
    left = ((texture - texture.min()) / np.ptp(texture)).astype(np.float32)
    move = np.float32([[1, 0, SHIFT[0]], [0, 1, SHIFT[1]]])
    right = cv2.warpAffine(
        left, move, (512, 512), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT
    )
    return left, right


def test_tie_points_follow_the_shift(pair):
    left_xy, right_xy, counts = tie_points(*pair, per_cell=8)
    offsets = right_xy - left_xy
    assert len(left_xy) >= 200 and counts["ransac"] >= len(left_xy)
    assert np.median(offsets, axis=0) == pytest.approx(SHIFT, abs=0.05)
    assert np.percentile(np.linalg.norm(offsets - SHIFT, axis=1), 95) < 0.5


def test_a_keypoint_budget_bounds_the_matches_and_keeps_the_shift(pair):
    """The coarse match's budget: SIFT keeps the strongest 300 keypoints per chip, so at
    most 300 matches pass the ratio test, and they still follow the shift."""
    left_xy, right_xy, counts = tie_points(*pair, per_cell=8, keypoints=300)
    _, _, full = tie_points(*pair, per_cell=8)
    assert MIN_MATCHES <= counts["ratio"] <= 300 < full["ratio"]
    assert np.median(right_xy - left_xy, axis=0) == pytest.approx(SHIFT, abs=0.05)


def test_tie_points_are_balanced_over_the_grid(pair):
    left_xy, _, _ = tie_points(*pair, per_cell=3)
    cells = np.minimum((left_xy[:, 1] * GRID / 512).astype(int), GRID - 1) * GRID + np.minimum(
        (left_xy[:, 0] * GRID / 512).astype(int), GRID - 1
    )
    per_cell = np.bincount(cells, minlength=GRID * GRID)
    assert per_cell.max() <= 3 and (per_cell > 0).sum() >= GRID * GRID - 2


def test_the_same_tie_points_every_run(pair):
    first, second = tie_points(*pair, per_cell=4), tie_points(*pair, per_cell=4)
    assert np.array_equal(first[0], second[0]) and np.array_equal(first[1], second[1])


def test_textureless_chips_are_refused_with_advice():
    flat = np.full((256, 256), 0.5, np.float32)
    with pytest.raises(OhrcError, match="tie points after the ratio test .* textureless"):
        tie_points(flat, flat, per_cell=4)


def test_a_large_chip_is_matched_by_patches_spread_over_it(tmp_path):
    """A chip too large to match whole (3400 x 2200 px): a coarse match maps each patch to
    its right area; the tie points follow the affine relation everywhere and cover every
    part of the window."""
    from pipeline.stage import StageContext
    from pipeline.stages.chips import write_chip
    from pipeline.stages.match import WHOLE_CHIP_PX, patch_tie_points

    rng = np.random.default_rng(5)
    shape = (2200, 3400)
    assert max(shape) > WHOLE_CHIP_PX
    texture = gaussian_filter(rng.normal(size=shape), 1.5)
    left = ((texture - texture.min()) / np.ptp(texture)).astype(np.float32)
    # right chip: 40 px further along, rotated by 0.3 degrees, as two passes' chips are
    move = cv2.getRotationMatrix2D((1700.0, 1100.0), 0.3, 1.0)
    move[:, 2] += (-40.0, 25.0)
    right = cv2.warpAffine(left, move, (shape[1], shape[0]), flags=cv2.INTER_CUBIC)
    write_chip(left, tmp_path / "left.tif")
    write_chip(right, tmp_path / "right.tif")
    context = StageContext({}, tmp_path, tmp_path, {})
    left_xy, right_xy, found = patch_tie_points(tmp_path, shape, 15, context)
    assert found["patches"] == 2 * 2
    predicted = left_xy @ move[:, :2].T + move[:, 2]
    assert np.percentile(np.linalg.norm(right_xy - predicted, axis=1), 95) < 0.5
    quadrants = {(int(x > shape[1] / 2), int(y > shape[0] / 2)) for x, y in left_xy}
    assert len(quadrants) == 4 and len(left_xy) >= 300
