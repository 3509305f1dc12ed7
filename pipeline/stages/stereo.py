"""Stage stereo: each tile of the left chip rectified from its tie points, then matched
densely (docs/architecture.md, Tiles).

Alignment choice: affine epipolar rectification from the bundle's tie points
(``pipeline.geometry.rectify``). It needs no reference DTM (which would first have to be aligned to
the images, kilometres away), keeps the chips at their native sampling, and over a tile of a
few thousand pixels leaves a row misalignment far below a pixel (reported), so the search
is one-dimensional and as small as the relief's parallax. Each tile (``pipeline.stages.tiles``)
takes the tie points around it, so its rectification and its disparity search range are its
own: along a long strip, the views' drift and the relief's range change from tile to tile.
A tile's chips reach beyond its core by the window's half size and ``PAD_PX``, so its core is
matched as the whole window would be; its disparities are kept for its core only.

With ``alignment: mapproject`` the tile is then matched a second time, the right chip
projected through the surface of its tie points and of the first match
(``pipeline.matching.mapproject``): slopes that the two views see very differently (high
B/H) match there, and the disparity written is the same rectified one, so triangulation
does not change.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from pipeline.errors import OhrcError
from pipeline.fileio import write_json
from pipeline.geometry.rectify import Rectification, rectify, warp, warp_right
from pipeline.matching.dense import MATCHERS, REFINED_MATCHERS, SUBPIXEL, dense_disparity
from pipeline.matching.mapproject import (
    BLOCK_PX,
    prior_disparity,
    residual_range,
    surface_points,
    total_disparity,
)
from pipeline.matching.shadow_edges import (
    SHADOW_FRACTION,
    filter_shadow_edges,
    normalised_threshold,
)
from pipeline.parameters import Parameter
from pipeline.stage import StageContext, read_finished
from pipeline.stages.chips import (
    chip_shape,
    crop_windows,
    read_chip_window,
    write_chip,
)
from pipeline.stages.tiles import TILE_SIZE, Tile, TilePlacement, layout, map_tiles, save_layout

log = logging.getLogger("ohrc.pipeline")

NCC_RADIUS = 4
"""Default matching window 9 x 9 (2.25 m at 0.25 m GSD): on the synthetic benchmark it keeps
crater rims sharper than 15 x 15 (NMAD 0.14 m against 0.17 m, RMSE 0.27 against 0.71 m)."""
MIN_NCC = 0.7
ALIGNMENTS = ("epipolar", "mapproject")
ALIGNMENT = "mapproject"
"""The default: on ``ohrc bench paper`` it never did worse than ``epipolar`` and halved the
stereo voids of the steepest region; on ``ohrc bench stereo`` the DEM's NMAD went from
0.113 to 0.106 m, at twice the stereo stage's time (README, Performance)."""
SUBPIXEL_STEP = "parabola"
"""The default sub-pixel step: the affine window is the most accurate but makes the stereo
stage about twice as long (README, Performance)."""
MAX_LEVELS = 512
RELIEF_ALLOWANCE = {"ncc": 1.0, "mgm": 1.0, "sgbm": 0.1}
"""Per matcher, the fraction of a tile's tie points' disparity spread its first match
searches beyond their range on either side (with the margin): a crater floor or a hill
between the tie points lies outside that range. ``ncc`` and ``mgm`` search coarse to fine,
so a pixel searches the levels around its coarse disparity only and the whole allowance
costs little (strip preset, 6144 x 4096 px, six tiles: a crater floor that one tile's
range had cut off at a seam came back, stereo coverage 90.8 -> 94.2 %, the stage's time
+4 %; README, Performance); OpenCV's ``sgbm`` costs span every level, so it keeps a tenth."""
PARAMETERS = (
    Parameter(
        "matcher",
        "string",
        "ncc",
        "dense matcher: NCC block matching searched coarse to fine, MGM (census costs, "
        "semi-global aggregation over 8 directions, searched coarse to fine), or OpenCV's "
        "semi-global matcher",
        choices=MATCHERS,
        advanced=False,
    ),
    Parameter(
        "alignment",
        "string",
        ALIGNMENT,
        "how the right chip is laid on the left before matching: affine epipolar "
        "rectification alone, or then projected through the surface of the tie points and "
        "a first match (mapproject: a second match, which recovers slopes the two views see "
        "very differently at high B/H and follows the relief within the windows)",
        choices=ALIGNMENTS,
        advanced=False,
    ),
    Parameter(
        "subpixel",
        "string",
        SUBPIXEL_STEP,
        "sub-pixel refinement of ncc and mgm: the parabola through the matching costs, or "
        "then a Lucas-Kanade fit on the images, which removes pixel locking: a translation "
        "step (lucas-kanade), or an affine-adaptive window that follows the relief's slope "
        "within it (affine: the most accurate; the stereo stage about twice as long)",
        choices=SUBPIXEL,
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
    TILE_SIZE,
)


def run(context: StageContext) -> dict:
    """The stereo stage: every tile of the left chip matched on its own (``match_tile``);
    figures of the whole window and per tile."""
    spec = context.spec
    crop, bundle = context.inputs["crop"], context.inputs["bundle"]
    left_xy, right_xy = chip_tie_points(bundle, crop)
    chips = read_finished(crop)["figures"]["chips"]
    width, height = crop_windows(crop)["left"].width, crop_windows(crop)["left"].height
    tiles = layout(width, height, spec["tile_px"])
    save_layout(tiles, context.out)
    settings = {
        key: spec[key]
        for key in (
            "matcher",
            "alignment",
            "subpixel",
            "ncc_radius",
            "min_ncc",
            "disparity_margin_px",
            "speckle_px",
        )
    }
    fraction = spec["shadow_fraction"]
    settings["shadow_thresholds"] = (
        [normalised_threshold(chips[side], fraction) for side in ("left", "right")]
        if fraction > 0
        else None
    )
    per_tile = map_tiles(context, tiles, match_tile, crop, left_xy, right_xy, settings)
    matched = [f for f in per_tile.values() if f.get("levels")]
    inside = sum(f["inside_px"] for f in per_tile.values())
    return {
        "matcher": spec["matcher"],
        "tiles": len(tiles),
        "tile_px": spec["tile_px"],
        "levels": max((f["levels"] for f in matched), default=0),
        "alignment": spec["alignment"],
        "disparity_min": min((f["disparity_min"] for f in matched), default=0),
        "ncc_radius": spec["ncc_radius"],
        "min_ncc": spec["min_ncc"],
        "row_residual_px": max((f["row_residual_px"] for f in matched), default=None),
        "valid_fraction": sum(f["valid_px"] for f in per_tile.values()) / max(inside, 1),
        "per_tile": per_tile,
    }


PAD_PX = 8
"""Chip pixels read beyond a tile's core on every side besides the matching window's half
size, so that the core's edge pixels are matched with their whole window."""
PRIOR_PAD_PX = 2 * BLOCK_PX
"""Chip pixels read beyond those with ``alignment: mapproject``: the prior surface at the
core's edge then rests on the first match's blocks beyond it, not on its extrapolation
and smoothing at the chip's edge (tiny preset, tiles of 128 px: the error's step across
seams 1.05 times that between neighbouring cells with them, 1.08 without)."""
MIN_TILE_TIES = 24
"""Tie points a tile's rectification and search range are fitted to: those around the
tile, else the nearest ones."""


def match_tile(
    tile: Tile,
    folder: Path,
    crop: Path,
    left_xy: np.ndarray,
    right_xy: np.ndarray,
    settings: dict,
) -> dict:
    """Match one tile: the left chip around its core against the right chip area its tie
    points map it onto, rectified from those tie points; writes ``disparity.tif``
    (levels: rectified left column u matches right column u + d), ``score.tif`` and
    ``tile.json`` (the rectification and where the two sub-chips lie in their chips)."""
    radius = settings["ncc_radius"]
    pad = radius + PAD_PX + (PRIOR_PAD_PX if settings["alignment"] == "mapproject" else 0)
    left_shape, right_shape = chip_shape(crop / "left.tif"), chip_shape(crop / "right.tif")
    left_box = _clip_box(
        (tile.x - pad, tile.y - pad, tile.x + tile.width + pad, tile.y + tile.height + pad),
        left_shape,
    )
    near = _tile_ties(tile, left_xy)
    lx, ly = left_box[:2]
    right_box = _right_box(left_box, left_xy[near], right_xy[near], settings, right_shape)
    if right_box is None:
        return _empty(tile)
    rx, ry = right_box[:2]
    left = read_chip_window(crop / "left.tif", left_box)
    right = read_chip_window(crop / "right.tif", right_box)
    local_left, local_right = left_xy[near] - (lx, ly), right_xy[near] - (rx, ry)
    rect = rectify(local_left, local_right, left.shape)
    low, levels = search_range(
        rect,
        local_left,
        local_right,
        settings["disparity_margin_px"],
        RELIEF_ALLOWANCE[settings["matcher"]],
    )
    left_r = warp(left, rect.left, rect.width, rect.height)
    flat = np.zeros((rect.height, rect.width + levels + 2 * radius), np.float32)
    # the first match of mapproject only shapes the surface the second one follows
    mapproject = settings["alignment"] == "mapproject"
    first_subpixel = "parabola" if mapproject else settings["subpixel"]
    found, score, shadow_figures = _matched(
        _warped(left, right, rect, left_r, flat, low), levels, settings, first_subpixel
    )
    disparity = np.where(np.isfinite(found), found + low, np.nan).astype(np.float32)
    projected: dict = {}
    if mapproject:
        disparity, score, shadow_figures, projected = _mapprojected(
            rect, (left, right), left_r, (local_left, local_right), disparity, settings
        )
    disparity = remove_speckles(disparity, settings["speckle_px"])
    write_chip(disparity, folder / "disparity.tif")
    write_chip(score, folder / "score.tif")
    placed = TilePlacement(rect, (lx, ly), (rx, ry))
    write_json(placed.as_dict(), folder / "tile.json")
    in_core = placed.in_core(tile, np.isfinite(left_r))
    return {
        "levels": levels,
        "disparity_min": low,
        **projected,
        "row_residual_px": rect.row_residual_px,
        "tie_points": int(near.sum()),
        "inside_px": int(in_core.sum()),
        "valid_px": int((in_core & np.isfinite(disparity)).sum()),
        "rectified_size": [rect.width, rect.height],
        **shadow_figures,
    }


def _mapprojected(
    rect: Rectification,
    chips: tuple[np.ndarray, np.ndarray],
    left_r: np.ndarray,
    ties: tuple[np.ndarray, np.ndarray],
    disparity: np.ndarray,
    settings: dict,
) -> tuple[np.ndarray, np.ndarray, dict, dict]:
    """The second match of ``alignment: mapproject``: the right sub-chip projected through
    the surface of the tile's tie points (sub-chip (x, y) in each) and of the first match's
    ``disparity`` (rectified levels), matched against the rectified left ``left_r``; its
    disparity (rectified levels), scores, shadow-edge figures, and the levels searched.
    ``chips``: the left and right sub-chips."""
    at, values = surface_points(rect, *ties, remove_speckles(disparity, settings["speckle_px"]))
    first, levels = residual_range(at, values, settings["disparity_margin_px"])
    width = rect.width + levels + 2 * settings["ncc_radius"]
    prior = prior_disparity(at, values, rect.height, width)
    found, score, shadow_figures = _matched(
        _warped(*chips, rect, left_r, prior, first), levels, settings, settings["subpixel"]
    )
    return (
        total_disparity(found, prior, first),
        score,
        shadow_figures,
        {"mapproject_levels": levels},
    )


def _warped(
    left: np.ndarray,
    right: np.ndarray,
    rect: Rectification,
    left_r: np.ndarray,
    shift: np.ndarray,
    first: float,
) -> Callable[[bool], tuple[np.ndarray, np.ndarray]]:
    """The rectified pair of the sub-chips ``left``, ``right`` as ``_matched`` takes it:
    called with ``sharp``, the left one (``left_r`` when not sharp) and the right one
    through ``shift`` and ``first`` (``pipeline.geometry.rectify.warp_right``)."""

    def pair(sharp: bool) -> tuple[np.ndarray, np.ndarray]:
        rectified = warp(left, rect.left, rect.width, rect.height, sharp) if sharp else left_r
        return rectified, warp_right(right, rect, shift, first, sharp)

    return pair


def _matched(
    warped: Callable[[bool], tuple[np.ndarray, np.ndarray]],
    levels: int,
    settings: dict,
    subpixel: str,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """A rectified pair (``_warped``) matched over ``levels`` on its bilinear frames
    (``dense_disparity``: levels found, NaN where none, and scores; sub-pixel by
    ``subpixel``, a fit on the images made on its sharp frames), then its shadow-edge
    matches removed; with that filter's figures."""
    radius = settings["ncc_radius"]
    left, right = warped(False)
    refined = subpixel != "parabola" and settings["matcher"] in REFINED_MATCHERS
    found, score = dense_disparity(
        left,
        right,
        levels,
        matcher=settings["matcher"],
        radius=radius,
        min_score=settings["min_ncc"],
        subpixel=subpixel,
        fit_pair=warped(True) if refined else None,
    )
    if settings["shadow_thresholds"] is None:
        return found, score, {}
    left_dark, right_dark = settings["shadow_thresholds"]
    found, figures = filter_shadow_edges(found, left, right, left_dark, right_dark, radius)
    return found, score, figures


def _empty(tile: Tile) -> dict:
    log.warning("tile %s: its tie points map it outside the right chip: nothing matched", tile.id)
    return {"levels": 0, "inside_px": tile.width * tile.height, "valid_px": 0}


def _clip_box(box: tuple[int, int, int, int], shape: tuple[int, int]) -> tuple[int, ...]:
    """A box (x0, y0, x1, y1), chip px, end exclusive, clipped to a chip of ``shape``."""
    x0, y0, x1, y1 = box
    return max(0, x0), max(0, y0), min(shape[1], x1), min(shape[0], y1)


def _tile_ties(tile: Tile, left_xy: np.ndarray) -> np.ndarray:
    """Which tie points a tile is fitted to: those within half a tile of its core, or the
    ``MIN_TILE_TIES`` nearest to its centre when there are fewer."""
    reach = max(tile.width, tile.height) / 2
    grown = Tile(
        tile.id,
        int(tile.x - reach),
        int(tile.y - reach),
        *(int(s + 2 * reach) for s in (tile.width, tile.height)),
    )
    near = grown.contains(left_xy[:, 0], left_xy[:, 1])
    if near.sum() >= MIN_TILE_TIES:
        return near
    centre = np.array([tile.x + tile.width / 2, tile.y + tile.height / 2])
    order = np.argsort(np.linalg.norm(left_xy - centre, axis=1), kind="stable")
    near = np.zeros(len(left_xy), bool)
    near[order[:MIN_TILE_TIES]] = True
    return near


def _right_box(
    left_box: tuple[int, ...],
    left_xy: np.ndarray,
    right_xy: np.ndarray,
    settings: dict,
    right_shape: tuple[int, int],
) -> tuple[int, ...] | None:
    """The right chip box (x0, y0, x1, y1) seeing a left box: its corners mapped by the
    affine fit of the tie points, grown by their misfit, the disparity margin and the
    window; None when it lies outside the right chip."""
    design = np.column_stack([left_xy, np.ones(len(left_xy))])
    fit = np.linalg.lstsq(design, right_xy, rcond=None)[0]
    residual = design @ fit - right_xy if len(left_xy) else np.zeros((1, 2))
    allowance = RELIEF_ALLOWANCE[settings["matcher"]] * float(np.ptp(residual, 0).max())
    misfit = float(np.abs(residual).max()) + allowance
    x0, y0, x1, y1 = left_box
    corners = np.array([[x0, y0, 1], [x1, y0, 1], [x1, y1, 1], [x0, y1, 1]], float) @ fit
    grow = misfit + settings["disparity_margin_px"] + settings["ncc_radius"] + 2 * PAD_PX
    low, high = corners.min(axis=0) - grow, corners.max(axis=0) + grow
    box = _clip_box(
        (
            int(np.floor(low[0])),
            int(np.floor(low[1])),
            int(np.ceil(high[0])),
            int(np.ceil(high[1])),
        ),
        right_shape,
    )
    return box if box[2] > box[0] + 1 and box[3] > box[1] + 1 else None


def chip_tie_points(bundle_dir: Path, crop_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """The bundle's inlier tie points in chip (x, y), OpenCV convention."""
    ties = np.load(bundle_dir / "tiepoints.npz")
    windows = crop_windows(crop_dir)
    left, right = (
        np.column_stack(windows[name].to_chip(ties[name][:, 0], ties[name][:, 1]))
        for name in ("left", "right")
    )
    return left, right


def search_range(
    rect: Rectification,
    left_xy: np.ndarray,
    right_xy: np.ndarray,
    margin_px: int,
    allowance: float,
) -> tuple[int, int]:
    """First disparity and number of levels covering the tie points' disparities with a
    margin (px) and ``allowance`` times their spread on either side (``RELIEF_ALLOWANCE``),
    at most ``MAX_LEVELS`` levels (the allowance shrinks first; OhrcError when the tie
    points and the margin alone span more)."""
    disparity = rect.disparities(left_xy, right_xy)
    low, high = np.percentile(disparity, [0.5, 99.5])
    spread = high - low
    low, high = low - margin_px, high + margin_px
    needed = int(np.ceil(high)) - int(np.floor(low)) + 1
    if needed > MAX_LEVELS:
        raise OhrcError(
            f"the tie points' disparities span {needed} levels (more than "
            f"{MAX_LEVELS}): the relief is too strong for this window; use a "
            "smaller window or check the tie points"
        )
    beyond = max(0.0, min(allowance * spread, (MAX_LEVELS - needed) / 2 - 1))
    first, last = int(np.floor(low - beyond)), int(np.ceil(high + beyond))
    return first, last - first + 1


def remove_speckles(disparity: np.ndarray, max_size: int, max_step: float = 1.0) -> np.ndarray:
    """Disparity with connected regions of fewer than ``max_size`` pixels (neighbours
    within ``max_step`` levels) set invalid (OpenCV's filterSpeckles, in 1/16 levels)."""
    fixed = np.where(np.isfinite(disparity), np.round(disparity * 16), -32768).astype(np.int16)
    cv2.filterSpeckles(fixed, -32768, max_size, int(max_step * 16))
    return np.where(fixed == -32768, np.nan, disparity).astype(np.float32)
