"""A tile's disparity search range (pipeline.stages.stereo.search_range) in closed form: the
tie points' range, the margin, and the relief allowance beyond them, capped at MAX_LEVELS."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import OhrcError
from pipeline.geometry.rectify import Rectification
from pipeline.stages.stereo import MAX_LEVELS, RELIEF_ALLOWANCE, search_range

MARGIN = 6
ALLOWANCE = RELIEF_ALLOWANCE["ncc"]


def _ties(
    disparities: list[float], each: int = 200
) -> tuple[Rectification, np.ndarray, np.ndarray]:
    """An identity rectification and tie points whose right x is the left x plus each of
    ``disparities`` (``each`` points apiece, so that the 0.5 and 99.5 percentiles are the
    smallest and largest disparity exactly)."""
    same = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    rect = Rectification(same, same.copy(), 512, 512, 0.0)
    rng = np.random.default_rng(1)
    left = rng.uniform(0, 512, (each * len(disparities), 2))
    shift = np.repeat(disparities, each)
    return rect, left, left + np.column_stack([shift, np.zeros_like(shift)])


def test_the_range_reaches_beyond_the_tie_points_by_the_margin_and_the_allowance() -> None:
    rect, left, right = _ties([10.0, 30.0])
    first, levels = search_range(rect, left, right, MARGIN, ALLOWANCE)
    allowance = ALLOWANCE * 20.0
    assert first == np.floor(10.0 - MARGIN - allowance)
    assert first + levels - 1 == np.ceil(30.0 + MARGIN + allowance)


def test_flat_tie_points_search_the_margin_only() -> None:
    rect, left, right = _ties([-3.0])
    assert search_range(rect, left, right, MARGIN, ALLOWANCE) == (-3 - MARGIN, 2 * MARGIN + 1)


def test_the_allowance_shrinks_to_keep_the_levels_within_the_maximum() -> None:
    rect, left, right = _ties([0.0, 400.0])
    first, levels = search_range(rect, left, right, MARGIN, ALLOWANCE)
    assert levels <= MAX_LEVELS
    assert first < -MARGIN and first + levels - 1 > 400 + MARGIN  # some allowance is left
    assert first + levels - 1 - (400 + MARGIN) == pytest.approx(-MARGIN - first, abs=1)


def test_tie_points_spanning_more_than_the_maximum_are_refused_naming_the_relief() -> None:
    rect, left, right = _ties([0.0, float(MAX_LEVELS)])
    with pytest.raises(OhrcError, match="relief is too strong"):
        search_range(rect, left, right, MARGIN, ALLOWANCE)
