"""Map-projected matching: the right view resampled through a prior surface onto the left view.

Square windows match where the two views see the ground alike. With a large B/H a slope
facing one view and turned from the other is stretched in one image and squeezed in the
other, so the same window covers different ground and the match fails (stereo voids). ASP
answers with ``mapproject``: both images projected onto a DTM, so that what is left to
match is the DTM's height error. Here the right chip is projected through the prior surface
into the left's rectified geometry (``pipeline.geometry.rectify.warp_right``): a left pixel
(u, v) is compared with the right rectified point (u + prior(u, v) + k, v), so a right
window is stretched as the surface's slope
stretches the ground, and the search ``k`` is the prior's error. The left chip is not
resampled again, and the total disparity prior + k lives in the ordinary rectified frame,
so triangulation goes back to the cameras through the tile's rectification unchanged.

The prior is a surface through the bundle's tie points and the block medians of a first,
epipolar match (rectified levels), linear over their Delaunay triangles and the nearest
point's outside them: the tie-point surface densified where square windows did match, in
the cameras' own frame; the second match fills in between. A reference DTM is not used:
before the align stage it is not in that frame (the supplied cameras can be kilometres
off; docs/architecture.md, Tiles).

Coordinates: rectified (u, v) px, OpenCV convention (the first pixel's centre at 0, 0);
disparity d means left column u matches right rectified column u + d.
"""

from __future__ import annotations

import numba
import numpy as np
from scipy.interpolate import LinearNDInterpolator, NearestNDInterpolator
from scipy.ndimage import gaussian_filter

from pipeline.geometry.rectify import Rectification, apply

LATTICE_PX = 8
"""Spacing (px) of the lattice the prior surface is evaluated on; bilinear between."""
BLOCK_PX = 16
"""Side (px) of the blocks whose median disparity of a first match joins the tie points."""
SMOOTHING = 2.0
"""Gaussian sigma (lattice cells: 16 px) the prior is smoothed by: the kinks of its
triangles, inside a window, bend the stretch of the right view and the match with it; on
the tiny preset in tiles of 128 px the DEM's NMAD went from 0.074 to 0.073 m and the
error's step across tile seams from 1.14 to 1.05 times that between neighbouring cells
(each tile has its own triangles)."""


def surface_points(
    rect: Rectification,
    left_xy: np.ndarray,
    right_xy: np.ndarray,
    disparity: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The points the prior surface passes through: left rectified (u, v) (N, 2) and their
    disparities (levels): the tie points (N, 2 chip (x, y) in each chip), and where a first
    match's ``disparity`` (rectified frame, NaN where none) is given, the median of each
    ``BLOCK_PX`` block at least half valid, at the block's centre."""
    at = apply(rect.left, left_xy)
    values = rect.disparities(left_xy, right_xy)
    if disparity is not None:
        rows, columns = (n // BLOCK_PX for n in disparity.shape)
        blocks = (
            disparity[: rows * BLOCK_PX, : columns * BLOCK_PX]
            .reshape(rows, BLOCK_PX, columns, BLOCK_PX)
            .transpose(0, 2, 1, 3)
            .reshape(rows, columns, -1)
        )
        dense = np.isfinite(blocks).mean(axis=2) >= 0.5
        median = np.nanmedian(blocks[dense], axis=1)
        block_v, block_u = np.nonzero(dense)
        centres = np.column_stack([block_u, block_v]) * BLOCK_PX + (BLOCK_PX - 1) / 2
        at, values = np.concatenate([at, centres]), np.concatenate([values, median])
    at, first = np.unique(np.round(at, 3), axis=0, return_index=True)
    return at, values[first]


def prior_disparity(at: np.ndarray, values: np.ndarray, height: int, width: int) -> np.ndarray:
    """The prior surface (float32 levels, ``height`` x ``width``) over the left rectified
    frame through ``surface_points``: linear over their Delaunay triangles, the nearest
    point's outside them, smoothed (``SMOOTHING``)."""
    us = np.arange(0, width + LATTICE_PX, LATTICE_PX, dtype=np.float64)
    vs = np.arange(0, height + LATTICE_PX, LATTICE_PX, dtype=np.float64)
    grid_u, grid_v = np.meshgrid(us, vs)
    lattice = gaussian_filter(_surface(at, values, grid_u, grid_v), SMOOTHING, mode="nearest")
    return _bilinear(lattice, height, width)


@numba.njit(cache=True)
def _bilinear(lattice: np.ndarray, height: int, width: int) -> np.ndarray:
    """Pixels (float32, ``height`` x ``width``) of a lattice (float64) of a node every
    ``LATTICE_PX`` px, the first at pixel (0, 0), bilinear between its nodes: linear
    along the columns first, then along the rows, in float64. Compiled, row by row (the
    numpy version's full-frame float64 temporaries took 0.2 s on a tile of the strip
    preset, more with another process streaming memory beside it); the same operations
    in the same order as that version, so the same bits in every process."""
    out = np.empty((height, width), np.float32)
    row = np.empty(lattice.shape[1], np.float64)
    for i in range(height):
        node, fraction = i // LATTICE_PX, (i % LATTICE_PX) / LATTICE_PX
        for c in range(lattice.shape[1]):
            row[c] = lattice[node, c] * (1 - fraction) + lattice[node + 1, c] * fraction
        for j in range(width):
            across, part = j // LATTICE_PX, (j % LATTICE_PX) / LATTICE_PX
            out[i, j] = np.float32(row[across] * (1 - part) + row[across + 1] * part)
    return out


def residual_range(at: np.ndarray, values: np.ndarray, margin_px: int) -> tuple[int, int]:
    """First level and number of levels to search around the prior (``warp_right``): its
    error estimated by cross-validation (the surface of every other point read at the
    others inside its triangles, both ways), twice its 90th percentile plus ``margin_px``
    on either side (the largest errors are those of the thin triangles along the hull,
    which stretch across the relief). Half the points overstate the error of all of them,
    which errs on the safe side."""
    errors = []
    for part in (0, 1):
        known, asked = np.arange(len(at)) % 2 == part, np.arange(len(at)) % 2 != part
        if known.sum() >= 3 and asked.any():
            read = LinearNDInterpolator(at[known], values[known])(at[asked])
            inside = np.isfinite(read)  # those beyond the half's hull would be extrapolated
            errors.append(np.abs(read[inside] - values[asked][inside]))
    error = np.concatenate(errors) if errors else np.zeros(0)
    spread = 2 * float(np.percentile(error, 90)) if error.size else 0.0
    half = int(np.ceil(spread)) + margin_px
    return -half, 2 * half + 1


def _surface(at: np.ndarray, value: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Values at (u, v): linear over the Delaunay triangles of points ``at`` (N, 2), the
    nearest point's outside them."""
    read = LinearNDInterpolator(at, value)(u, v)
    outside = ~np.isfinite(read)
    read[outside] = NearestNDInterpolator(at, value)(u[outside], v[outside])
    return read


def total_disparity(levels: np.ndarray, prior: np.ndarray, first: int) -> np.ndarray:
    """Rectified disparity (float32, NaN where ``levels`` is) of matches found at sub-pixel
    ``levels`` k in the right view warped through ``prior`` (``warp_right``): left (u, v)
    matched warped column u + k, which holds the right rectified column u + k + prior(v,
    u + k) + first (``prior`` read by linear interpolation along the row, clamped at its
    ends)."""
    return _total_disparity(
        np.ascontiguousarray(levels, np.float32), np.ascontiguousarray(prior, np.float32), first
    )


@numba.njit(cache=True)
def _total_disparity(levels: np.ndarray, prior: np.ndarray, first: int) -> np.ndarray:
    """``total_disparity``, pixel by pixel (compiled: numpy's gathers of the prior along
    the rows took 0.7 s on a tile of the strip preset); the prior read and summed in
    float64, the levels and ``first`` added in float32."""
    h, w = levels.shape
    last = prior.shape[1] - 1
    out = np.empty((h, w), np.float32)
    for row in range(h):
        for u in range(w):
            level = levels[row, u]
            if not np.isfinite(level):
                out[row, u] = np.nan
                continue
            at = min(max(u + np.float64(level), 0.0), np.float64(last))
            column = min(int(np.floor(at)), last - 1)
            fraction = at - column
            read = (
                np.float64(prior[row, column]) * (1 - fraction)
                + np.float64(prior[row, column + 1]) * fraction
            )
            out[row, u] = np.float32(np.float64(np.float32(first) + level) + read)
    return out
