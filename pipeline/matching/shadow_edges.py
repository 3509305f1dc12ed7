"""Rejection of false matches locked onto cast-shadow edges.

The two images of a pair are taken under different suns, so a shadow's edge falls on other
ground in each. A matching window that holds a shadow edge correlates best where the edges
line up, which is not where the ground does: on the synthetic benchmark such windows, 9 % of
the valid pixels, carry 94 % of the height errors above 1 m (rows up to 20 m off).

The rule: a pixel is *affected* when its window holds a shadow pixel of the left image, or
when the window it matched in the right image holds one of the right image's. An affected
pixel keeps its disparity only if that agrees, within ``tolerance_px``, with the plane fitted
by least squares to the valid disparities of unaffected pixels within ``reach_px`` (sampled
every other row and column); with fewer than ``min_support`` of those (an island of matches
inside a shadow) it is rejected. The plane, rather than a median, follows the slope of the
lit ground beside a shadow, which lies on one side of the pixel only. Unaffected pixels are
never changed.

Shadow is a brightness at or below ``SHADOW_FRACTION`` of the chip's mean DN (cast shadows
hold scattered light of about 1 % of the sunlit level, plus noise), given in the matcher's
normalised units through the chip statistics of the crop stage.
"""

from __future__ import annotations

import cv2
import numba
import numpy as np

SHADOW_FRACTION = 0.05
"""Shadow: DN at or below this fraction of the chip's mean DN."""
REACH_PX = 12
"""Half-size (px) of the neighbourhood whose unaffected pixels define the local plane."""
TOLERANCE_PX = 1.5
"""Largest disparity difference (px) from that plane an affected pixel may keep."""
MIN_SUPPORT = 12
"""Fewest unaffected valid samples (of the every-other-pixel grid) a plane needs."""


def normalised_threshold(stats: dict, fraction: float = SHADOW_FRACTION) -> float:
    """The shadow threshold of a chip in its normalised units (crop stage: mean - 2 sigma
    maps to 0, mean + 2 sigma to 1); ``stats`` holds its ``mean_dn`` and ``sigma_dn``."""
    mean, sigma = float(stats["mean_dn"]), float(stats["sigma_dn"])
    return (fraction * mean - (mean - 2 * sigma)) / (4 * sigma)


def touches(mask: np.ndarray, radius: int) -> np.ndarray:
    """Pixels whose (2 radius + 1)^2 window holds a pixel of ``mask``."""
    kernel = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
    return cv2.dilate(mask.astype(np.uint8), kernel) > 0


def filter_shadow_edges(
    disparity: np.ndarray,
    left: np.ndarray,
    right: np.ndarray,
    left_dark: float,
    right_dark: float,
    radius: int,
    reach_px: int = REACH_PX,
    tolerance_px: float = TOLERANCE_PX,
    min_support: int = MIN_SUPPORT,
) -> tuple[np.ndarray, dict]:
    """The disparity (levels; left column x matched right column x + d, NaN invalid) with
    the affected pixels that disagree with their lit neighbours set to NaN, and figures.
    ``left`` and ``right`` are the rectified normalised chips (NaN outside), ``*_dark``
    their shadow thresholds, ``radius`` the matching window's half-size."""
    left_band = touches(np.nan_to_num(left, nan=1.0) <= left_dark, radius)
    right_band = touches(np.nan_to_num(right, nan=1.0) <= right_dark, radius)
    valid = np.isfinite(disparity)
    affected = _affected(disparity, left_band, right_band)
    kept = _check(disparity, affected, reach_px, np.float32(tolerance_px), min_support)
    rejected = affected & ~kept
    out = np.where(rejected, np.nan, disparity).astype(np.float32)
    count = max(int(valid.sum()), 1)
    return out, {
        "shadow_fraction_left": float((left <= left_dark).mean()),
        "shadow_edge_checked_fraction": float(affected.sum() / count),
        "shadow_edge_rejected_fraction": float(rejected.sum() / count),
    }


@numba.njit(cache=True)
def _affected(disparity: np.ndarray, left_band: np.ndarray, right_band: np.ndarray) -> np.ndarray:
    """The valid pixels (finite ``disparity``, levels) in the left chip's band or matched
    (column x + d rounded half to even, held inside the right chip) into the right's.
    Compiled: numpy's index arrays of every valid pixel took 0.3 s a strip preset tile."""
    h, w = disparity.shape
    last = right_band.shape[1] - 1
    affected = np.zeros((h, w), np.bool_)
    for y in range(h):
        for x in range(w):
            d = disparity[y, x]
            if d != d:  # NaN
                continue
            if left_band[y, x]:
                affected[y, x] = True
            else:
                matched = min(max(int(np.rint(x + np.float64(d))), 0), last)
                affected[y, x] = right_band[y, matched]
    return affected


@numba.njit(parallel=True, cache=True)
def _check(
    disparity: np.ndarray, affected: np.ndarray, reach: int, tolerance: np.float32, min_support: int
) -> np.ndarray:
    """Whether each affected pixel agrees with the plane of its unaffected valid neighbours
    (True elsewhere)."""
    h, w = disparity.shape
    kept = np.ones((h, w), np.bool_)
    for y in numba.prange(h):
        for x in range(w):
            if affected[y, x]:
                kept[y, x] = _agrees(disparity, affected, y, x, reach, tolerance, min_support)
    return kept


@numba.njit(cache=True)
def _agrees(
    disparity: np.ndarray,
    affected: np.ndarray,
    y: int,
    x: int,
    reach: int,
    tolerance: np.float32,
    min_support: int,
) -> bool:
    """Least-squares plane d = a + b u + c v over the unaffected valid samples at offsets
    (u, v) from (x, y), every other pixel within ``reach``; |d(x, y) - a| <= tolerance."""
    h, w = disparity.shape
    n = su = sv = suu = suv = svv = sd = sud = svd = 0.0
    for v in range(-reach, reach + 1, 2):
        yy = y + v
        if yy < 0 or yy >= h:
            continue
        for u in range(-reach, reach + 1, 2):
            xx = x + u
            if xx < 0 or xx >= w or affected[yy, xx]:
                continue
            d = disparity[yy, xx]
            if d != d:  # NaN
                continue
            n += 1.0
            su += u
            sv += v
            suu += u * u
            suv += u * v
            svv += v * v
            sd += d
            sud += u * d
            svd += v * d
    if n < min_support:
        return False
    # a of the normal equations [[n su sv] [su suu suv] [sv suv svv]] (a b c) = (sd sud svd),
    # by Cramer's rule (no arrays in this per-pixel call)
    minor_uv = suu * svv - suv * suv
    det = n * minor_uv - su * (su * svv - suv * sv) + sv * (su * suv - suu * sv)
    if abs(det) < 1e-9 * n**3:  # samples on a line: use their mean
        return abs(disparity[y, x] - sd / n) <= tolerance
    det_a = sd * minor_uv - su * (sud * svv - suv * svd) + sv * (sud * suv - suu * svd)
    return abs(disparity[y, x] - det_a / det) <= tolerance
