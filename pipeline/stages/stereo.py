"""Stage stereo: rectify the chips from the tie points, then dense NCC matching by tiles.

Alignment choice: affine epipolar rectification from the bundle's tie points
(``pipeline.geometry.rectify``). It needs no reference DTM (which would first have to be aligned to
the images, kilometres away), keeps the chips at their native sampling, and over an ROI of
a few thousand pixels leaves a row misalignment far below a pixel (reported), so the search
is one-dimensional and as small as the relief's parallax.
Tiles of rows, overlapping by the window's half-size, are matched independently (over a
Dask client when the job has one, otherwise one after the other with the matcher's own
threads): the disparities do not depend on the tiling beyond float32 rounding, and the
serial and Dask runs are equal bit for bit.
"""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np

from pipeline.errors import OhrcError
from pipeline.geometry.rectify import Rectification, apply, rectify, warp
from pipeline.matching.dense import MATCHERS, dense_disparity
from pipeline.matching.ncc import match
from pipeline.matching.shadow_edges import (
    SHADOW_FRACTION,
    filter_shadow_edges,
    normalised_threshold,
)
from pipeline.parameters import Parameter
from pipeline.stage import StageContext, read_finished
from pipeline.stages.chips import crop_windows, read_chip, write_chip

NCC_RADIUS = 4
"""Default matching window 9 x 9 (2.25 m at 0.25 m GSD): on the synthetic benchmark it keeps
crater rims sharper than 15 x 15 (NMAD 0.14 m against 0.17 m, RMSE 0.27 against 0.71 m)."""
MIN_NCC = 0.7
TILE_ROWS = 256
"""Rows per matching tile: 11 tiles for a 2048 x 2048 chip turned by 45 degrees, enough
to keep two Dask workers busy, few enough that the tiles' overlaps cost little."""
MAX_LEVELS = 512
PARAMETERS = (
    Parameter(
        "matcher",
        "string",
        "ncc",
        "dense matcher: NCC block matching searched coarse to fine, MGM (census costs, "
        "semi-global aggregation over 8 directions), both refined to sub-pixel on the "
        "images, or OpenCV's semi-global matcher",
        choices=MATCHERS,
        advanced=False,
    ),
    Parameter(
        "ncc_radius",
        "integer",
        NCC_RADIUS,
        "half-width of the NCC window (4 gives 9 x 9 pixels)",
        unit="px",
        minimum=1,
        maximum=15,
    ),
    Parameter("min_ncc", "number", MIN_NCC, "lowest NCC score a match keeps", minimum=0, maximum=1),
    Parameter(
        "disparity_margin_px",
        "integer",
        6,
        "search beyond the tie points' disparity range on either side",
        unit="px",
        minimum=0,
        maximum=200,
    ),
    Parameter(
        "speckle_px",
        "integer",
        100,
        "connected disparity regions smaller than this are removed",
        unit="px",
        minimum=0,
        maximum=100000,
    ),
    Parameter(
        "shadow_fraction",
        "number",
        SHADOW_FRACTION,
        "cast-shadow threshold as a "
        "fraction of the chip's mean brightness (0 turns the shadow-edge filter off)",
        minimum=0,
        maximum=1,
    ),
)


def run(context: StageContext) -> dict:
    spec = context.spec
    radius, min_score = spec["ncc_radius"], spec["min_ncc"]
    crop = context.inputs["crop"]
    left, right = read_chip(crop / "left.tif"), read_chip(crop / "right.tif")
    left_xy, right_xy = chip_tie_points(context.inputs["bundle"], crop)
    rect = rectify(left_xy, right_xy, left.shape)
    low, levels = search_range(rect, left_xy, right_xy, spec["disparity_margin_px"])
    right_matrix = right_for_levels(rect, low)
    left_r = warp(left, rect.left, rect.width, rect.height)
    right_r = warp(right, right_matrix, rect.width + levels + 2 * radius, rect.height)
    disparity, score = dense_disparity(
        left_r, right_r, levels, matcher=spec["matcher"], radius=radius, min_score=min_score
    )
    fraction = spec["shadow_fraction"]
    shadow_figures: dict = {}
    if fraction > 0:
        chips = read_finished(crop)["figures"]["chips"]
        disparity, shadow_figures = filter_shadow_edges(
            disparity,
            left_r,
            right_r,
            normalised_threshold(chips["left"], fraction),
            normalised_threshold(chips["right"], fraction),
            radius,
        )
    disparity = remove_speckles(disparity, spec["speckle_px"])
    shifted = np.where(np.isfinite(disparity), disparity + low, np.nan).astype(np.float32)
    with ThreadPoolExecutor(2) as pool:  # compression runs outside the GIL
        list(
            pool.map(
                write_chip,
                (shifted, score),
                (context.out / "disparity.tif", context.out / "score.tif"),
            )
        )
    with open(context.out / "rectification.json", "w") as stream:
        json.dump(rect.as_dict(), stream)
    inside = np.isfinite(left_r)
    valid = np.isfinite(disparity)
    return {
        "matcher": spec["matcher"],
        "levels": levels,
        "disparity_min": low,
        "ncc_radius": radius,
        "min_ncc": min_score,
        "row_residual_px": rect.row_residual_px,
        "valid_fraction": float(valid.sum() / max(inside.sum(), 1)),
        "rectified_size": [rect.width, rect.height],
        **shadow_figures,
    }


def chip_tie_points(bundle_dir: Path, crop_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """The bundle's inlier tie points in chip (x, y), OpenCV convention."""
    ties = np.load(bundle_dir / "tiepoints.npz")
    windows = crop_windows(crop_dir)
    left, right = (
        np.column_stack(windows[name].to_chip(ties[name][:, 0], ties[name][:, 1]))
        for name in ("left", "right")
    )
    return left, right


def right_for_levels(rect: Rectification, low: int) -> np.ndarray:
    """The right chip's rectifying map shifted so that disparity ``low`` becomes level 0."""
    matrix = rect.right.copy()
    matrix[0, 2] -= low
    return matrix


def search_range(
    rect: Rectification, left_xy: np.ndarray, right_xy: np.ndarray, margin_px: int
) -> tuple[int, int]:
    """First disparity and number of levels covering the tie points' disparities with a
    margin (px) and a tenth of their spread."""
    disparity = apply(rect.right, right_xy)[:, 0] - apply(rect.left, left_xy)[:, 0]
    low, high = np.percentile(disparity, [0.5, 99.5])
    pad = margin_px + 0.1 * (high - low)
    first, last = int(np.floor(low - pad)), int(np.ceil(high + pad))
    levels = last - first + 1
    if levels > MAX_LEVELS:
        raise OhrcError(
            f"the tie points' disparities span {levels} levels (more than "
            f"{MAX_LEVELS}): the relief is too strong for this window; use a "
            "smaller window or check the tie points"
        )
    return first, levels


def match_tiles(
    left: np.ndarray,
    right: np.ndarray,
    levels: int,
    radius: int,
    min_score: float,
    context: StageContext,
) -> tuple[np.ndarray, np.ndarray]:
    """Disparity and score of the whole rectified pair, matched by row tiles."""
    h = left.shape[0]
    starts = list(range(0, h, TILE_ROWS))
    disparity = np.full(left.shape, np.nan, np.float32)
    score = np.full(left.shape, np.nan, np.float32)

    def bounds(start: int) -> tuple[int, int]:
        return max(0, start - radius), min(h, start + TILE_ROWS + radius)

    def place(start: int, result) -> None:
        lo, hi = bounds(start)
        stop = min(h, start + TILE_ROWS)
        disparity[start:stop] = result[0][start - lo : stop - lo]
        score[start:stop] = result[1][start - lo : stop - lo]

    if context.client is not None:
        futures = [
            context.client.submit(
                _tile,
                left[slice(*bounds(s))],
                right[slice(*bounds(s))],
                levels,
                radius,
                min_score,
                pure=False,
            )
            for s in starts
        ]
        for i, (start, future) in enumerate(zip(starts, futures)):
            context.check_cancelled()
            place(start, future.result())
            context.report((i + 1) / len(starts))
    else:
        for i, start in enumerate(starts):
            context.check_cancelled()
            lo, hi = bounds(start)
            place(start, _tile(left[lo:hi], right[lo:hi], levels, radius, min_score))
            context.report((i + 1) / len(starts))
    return disparity, score


def _tile(left: np.ndarray, right: np.ndarray, levels: int, radius: int, min_score: float):
    result = match(left, right, levels, radius, min_score)
    return result.disparity, result.score


def remove_speckles(disparity: np.ndarray, max_size: int, max_step: float = 1.0) -> np.ndarray:
    """Disparity with connected regions of fewer than ``max_size`` pixels (neighbours
    within ``max_step`` levels) set invalid (OpenCV's filterSpeckles, in 1/16 levels)."""
    fixed = np.where(np.isfinite(disparity), np.round(disparity * 16), -32768).astype(np.int16)
    cv2.filterSpeckles(fixed, -32768, max_size, int(max_step * 16))
    return np.where(fixed == -32768, np.nan, disparity).astype(np.float32)
