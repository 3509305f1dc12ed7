"""The dense matchers behind one call: ``dense_disparity`` over a rectified pair.

Matchers (``MATCHERS``): ``ncc``, normalised cross-correlation block matching searched
coarse to fine (``pipeline.matching.pyramid`` over ``pipeline.matching.ncc``); ``mgm``,
census costs with more-global semi-global aggregation (``pipeline.matching.mgm``); both
left-right checked, and refined to sub-pixel by a parabola or on the images
(``pipeline.matching.subpixel``: a translation step or an affine-adaptive window);
and ``sgbm``, OpenCV's semi-global matcher (census-like Birchfield-Tomasi costs, 5 x 5
blocks), its own sub-pixel interpolation. Convention everywhere: float32 chips in [0, 1]
with NaN for no data, left pixel x matches right pixel x + d, d in [0, levels).
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.errors import OhrcError
from pipeline.matching.mgm import mgm
from pipeline.matching.pyramid import coarse_to_fine
from pipeline.matching.subpixel import refine, refine_affine

MATCHERS = ("ncc", "mgm", "sgbm")
SUBPIXEL = ("parabola", "lucas-kanade", "affine")
REFINED_MATCHERS = ("ncc", "mgm")
"""The matchers ``subpixel`` applies to (``sgbm`` has its own sub-pixel interpolation)."""


def dense_disparity(
    left: np.ndarray,
    right: np.ndarray,
    levels: int,
    *,
    matcher: str,
    radius: int,
    min_score: float,
    subpixel: str,
    fit_pair: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Disparity (float32 levels, NaN where no match) and score (float32: the NCC of the
    match for ``ncc``, NaN where the left window has no statistics; 1 where valid for the
    others) of a rectified pair, ``right`` compared at columns x .. x + levels - 1.
    ``radius``: the NCC window's and the sub-pixel fit's half-width (px); ``min_score``:
    the lowest NCC an ``ncc`` match keeps; ``subpixel`` (``SUBPIXEL``): the parabola through
    the costs around the best level only (``parabola``), or then, for ``ncc`` and ``mgm``, a
    Lucas-Kanade fit on the images that removes pixel locking: one translation step
    (``lucas-kanade``, about half an NCC match's time) or an affine-adaptive window that
    also follows the disparity's slope within the window (``affine``, about 1.9 matches';
    ``server.jobs.estimate.SUBPIXEL_PASSES``). ``fit_pair``: the pair that fit is made on
    when it is not the matched one (the same frames resampled sharp,
    ``pipeline.geometry.rectify.warp``)."""
    if subpixel not in SUBPIXEL:
        raise OhrcError(f"unknown subpixel {subpixel!r}: choose one of {', '.join(SUBPIXEL)}")
    fitted = {"lucas-kanade": refine, "affine": refine_affine}.get(
        subpixel, lambda _l, _r, d, _radius: d
    )
    fit_left, fit_right = fit_pair or (left, right)

    def step(disparity: np.ndarray) -> np.ndarray:
        return fitted(fit_left, fit_right, disparity, radius)

    if matcher == "ncc":
        result = coarse_to_fine(left, right, levels, radius, min_score)
        return step(result.disparity), result.score
    if matcher == "mgm":
        disparity = step(mgm(left, right, levels))
    elif matcher == "sgbm":
        disparity = sgbm_disparity(left, right, levels)
    else:
        raise OhrcError(f"unknown matcher {matcher!r}: choose one of {', '.join(MATCHERS)}")
    return disparity, np.where(np.isfinite(disparity), np.float32(1), np.float32(np.nan))


def sgbm_disparity(left: np.ndarray, right: np.ndarray, levels: int) -> np.ndarray:
    """OpenCV's semi-global matcher (``opencv_sgbm``) in our convention."""
    levels16 = -(-levels // 16) * 16
    return opencv_disparity(opencv_sgbm(levels16), left, right, levels16)


def opencv_sgbm(levels16: int, mode: int = cv2.STEREO_SGBM_MODE_SGBM):
    """OpenCV's semi-global matcher over [0, levels16) (a multiple of 16): 5 x 5 blocks,
    penalties 8 and 32 per block pixel, uniqueness 5 %, left-right check within 1 level;
    ``mode`` its paths (5 directions by default, ``STEREO_SGBM_MODE_SGBM_3WAY``: 3)."""
    return cv2.StereoSGBM.create(
        minDisparity=0,
        numDisparities=levels16,
        blockSize=5,
        P1=8 * 25,
        P2=32 * 25,
        uniquenessRatio=5,
        disp12MaxDiff=1,
        mode=mode,
    )


def opencv_disparity(matcher, left: np.ndarray, right: np.ndarray, levels16: int) -> np.ndarray:
    """An OpenCV stereo matcher on a rectified pair, in our convention (left x matches right
    x + d, d in [0, levels16)); NaN where it found no match. OpenCV matches its left image
    at x with its right image at x - d, so it is given our right image as its left one,
    and each disparity is moved from its right pixel to its left pixel."""
    ours_right, ours_left = opencv_inputs(left, right, levels16)
    return from_opencv(matcher.compute(ours_right, ours_left), left)


def opencv_inputs(
    left: np.ndarray, right: np.ndarray, levels16: int
) -> tuple[np.ndarray, np.ndarray]:
    """The pair as OpenCV's matchers take it: 8-bit, no data as 0, equal widths covering
    the left width plus the search range; (OpenCV's left = our right, OpenCV's right)."""
    width = max(right.shape[1], left.shape[1] + levels16)
    ours_right = np.zeros((right.shape[0], width), np.uint8)
    ours_right[:, : right.shape[1]] = np.nan_to_num(right * 255).clip(0, 255)
    ours_left = np.zeros_like(ours_right)
    ours_left[:, : left.shape[1]] = np.nan_to_num(left * 255).clip(0, 255)
    return ours_right, ours_left


def from_opencv(raw: np.ndarray, left: np.ndarray) -> np.ndarray:
    """OpenCV's fixed-point disparities (1/16 level, on its left image = our right one)
    moved to our left pixels, NaN where none or where the left chip has no data."""
    by_right = np.where(raw >= 0, raw / 16.0, np.nan)
    out = np.full(left.shape, np.nan, np.float32)
    rows, cols = np.nonzero(np.isfinite(by_right))
    d = by_right[rows, cols]
    target = np.rint(cols - d).astype(int)
    keep = (target >= 0) & (target < left.shape[1])
    out[rows[keep], target[keep]] = d[keep]
    return np.where(np.isfinite(left), out, np.nan).astype(np.float32)
