"""Synthetic rectified pairs with a known sub-pixel disparity, rendered independently of
the matchers' own interpolation: each pixel is the mean of ``OVERSAMPLE`` samples of a
finer texture (linear interpolation at the fine scale), as a detector integrates."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter

OVERSAMPLE = 4


def rendered_pair(
    height: int, width: int, levels: int, seed: int = 0, noise: float = 0.005
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(left, right, truth): float32 images in [0, 1], the right one ``levels`` columns
    wider, and the truth disparity (levels, float64) under which left x shows the ground
    of right x + d: a plane rising from 0.25 to 0.7 of the range across the columns plus a
    sinusoid along the rows, so every fractional part occurs equally often."""
    rng = np.random.default_rng(seed)
    k = OVERSAMPLE
    fine_width = (width + levels + 4) * k
    fine = gaussian_filter(rng.random((height, fine_width)), (1.0, 1.2 * k))
    fine = (fine - fine.min()) / np.ptp(fine)
    rows, cols = np.mgrid[0:height, 0:width].astype(np.float64)
    truth = levels * (0.25 + 0.45 * cols / width) + 1.5 * np.sin(rows / 17.0)
    u = np.arange(fine_width, dtype=np.float64)
    offsets = (np.arange(k) + 0.5)[None, None, :]
    right = fine[:, : (width + levels) * k].reshape(height, width + levels, k).mean(axis=2)
    left = np.empty((height, width))
    for y in range(height):
        at = (cols[y, :, None] + truth[y, :, None]) * k + offsets[0] - 0.5
        left[y] = np.interp(at, u, fine[y]).mean(axis=1)
    left += rng.normal(0, noise, left.shape)
    right += rng.normal(0, noise, right.shape)
    return left.astype(np.float32), right.astype(np.float32), truth


def fraction_histogram(disparity: np.ndarray, bins: int = 10) -> np.ndarray:
    """Counts of the valid disparities' fractional parts in equal bins, over their mean."""
    fractions = np.mod(disparity[np.isfinite(disparity)], 1.0)
    counts = np.histogram(fractions, bins=bins, range=(0.0, 1.0))[0]
    return counts / counts.mean()


def nmad(values: np.ndarray) -> float:
    values = values[np.isfinite(values)]
    return float(1.4826 * np.median(np.abs(values - np.median(values))))
