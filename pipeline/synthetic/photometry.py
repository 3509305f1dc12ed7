"""Terrain radiance for a sun and a viewer: Lunar-Lambert reflectance and cast shadows.

Directions are unit vectors in the site's local east-north-up frame; grids are in the
site's local projection (rows run south, columns east), posted at ``posting_m`` metres.
"""

from __future__ import annotations

import numba
import numpy as np

SHADOW_FILL = 0.01
"""Radiance left in cast shadows, as a fraction of the flat-terrain radiance (secondary
illumination from sunlit slopes)."""


def lunar_lambert_weight(phase_deg: np.ndarray | float) -> np.ndarray:
    """The limb-darkening parameter L of the Lunar-Lambert function at a phase angle (deg),
    as McEwen's polynomial fit: L = 1 - 0.019 a + 2.42e-4 a^2 - 1.46e-6 a^3."""
    a = np.asarray(phase_deg, dtype=float)
    return 1.0 - 0.019 * a + 2.42e-4 * a**2 - 1.46e-6 * a**3


def radiance(
    heights: np.ndarray, albedo: np.ndarray, posting_m: float, sun: np.ndarray, view: np.ndarray
) -> np.ndarray:
    """Reflected radiance (relative units) of each cell: albedo times Lunar-Lambert, zero
    on slopes turned away from the sun or viewer, dimmed to SHADOW_FILL in cast shadows.

    Slopes are central differences (one-sided at the edges) of the height grid.
    """
    sun, view = np.asarray(sun, dtype=float), np.asarray(view, dtype=float)
    weight = float(lunar_lambert_weight(np.degrees(np.arccos(np.clip(sun @ view, -1, 1)))))
    flat = 2 * weight * sun[2] / (sun[2] + view[2]) + (1 - weight) * sun[2]
    shadow = cast_shadows(heights, posting_m, sun)
    return _radiance(
        np.ascontiguousarray(heights, dtype=np.float64),
        albedo,
        shadow,
        posting_m,
        sun,
        view,
        weight,
        SHADOW_FILL * flat,
    )


@numba.njit(cache=True, parallel=True)
def _radiance(heights, albedo, shadow, posting, sun, view, weight, shadow_level):
    rows, cols = heights.shape
    out = np.empty((rows, cols), dtype=np.float32)
    for r in numba.prange(rows):
        r0, r1 = max(r - 1, 0), min(r + 1, rows - 1)
        for c in range(cols):
            if shadow[r, c]:
                out[r, c] = albedo[r, c] * shadow_level
                continue
            c0, c1 = max(c - 1, 0), min(c + 1, cols - 1)
            d_east = (heights[r, c1] - heights[r, c0]) / ((c1 - c0) * posting)
            d_north = (heights[r0, c] - heights[r1, c]) / ((r1 - r0) * posting)  # rows run south
            norm = np.sqrt(d_east * d_east + d_north * d_north + 1.0)
            cos_i = (-d_east * sun[0] - d_north * sun[1] + sun[2]) / norm
            cos_e = (-d_east * view[0] - d_north * view[1] + view[2]) / norm
            if cos_i <= 0 or cos_e <= 0:
                out[r, c] = 0.0
            else:
                out[r, c] = albedo[r, c] * (
                    2 * weight * cos_i / (cos_i + cos_e) + (1 - weight) * cos_i
                )
    return out


def cast_shadows(heights: np.ndarray, posting_m: float, sun: np.ndarray) -> np.ndarray:
    """Boolean grid of the cells in the shadow of other terrain, for a sun direction (ENU).

    A sweep away from the sun carries the lowest height still in sunlight from row to row
    (rows of the grid axis closest to the sun's azimuth, interpolated between cells).
    """
    east, north, up = (float(c) for c in sun)
    if up <= 0:
        return np.ones(heights.shape, dtype=bool)
    grid = np.asarray(heights)
    transpose = abs(east) > abs(north)
    # Towards the sun in (row, col) index steps: rows run south, columns east.
    step_row, step_col = (-north, east) if not transpose else (east, -north)
    if transpose:
        grid = grid.T
    flip = step_row > 0
    if flip:
        grid = grid[::-1]
    offset = step_col / abs(step_row)  # columns per row step, towards the sun
    drop = posting_m * np.hypot(1.0, offset) * up / np.hypot(east, north)
    shadow = _sweep(np.ascontiguousarray(grid, dtype=np.float64), offset, drop)  # one copy
    if flip:
        shadow = shadow[::-1]
    return shadow.T if transpose else shadow


@numba.njit(cache=True)
def _sweep(heights, offset, drop):
    rows, cols = heights.shape
    level = heights.copy()  # top of the sunlit volume: the shadow surface
    shadow = np.zeros((rows, cols), dtype=np.bool_)
    for r in range(1, rows):
        for c in range(cols):
            up_col = c + offset
            if up_col < 0 or up_col > cols - 1:
                continue
            c0 = min(int(up_col), cols - 2)
            f = up_col - c0
            ray = (level[r - 1, c0] * (1 - f) + level[r - 1, c0 + 1] * f) - drop
            if ray > heights[r, c]:
                shadow[r, c] = True
                level[r, c] = ray
    return shadow
