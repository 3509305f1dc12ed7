"""Stage match: SIFT tie points between the two chips, ratio test, RANSAC, balanced in space.

Tie points are saved in full-image CSM coordinates (line, sample; pixel centres at .5).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pipeline.errors import OhrcError
from pipeline.fileio import save_arrays
from pipeline.parameters import Parameter
from pipeline.stage import StageContext
from pipeline.stages.chips import (
    chip_shape,
    crop_windows,
    read_chip,
    read_chip_decimated,
    read_chip_window,
)
from pipeline.stages.tiles import map_ordered

RATIO = 0.8
RANSAC_PX = 1.5
MIN_MATCHES = 30
MAX_KEYPOINTS = 20000
"""The strongest keypoints kept per chip (matching is approximate nearest neighbours)."""
RANDOM_SEED = 20240816
GRID = 8
"""Tie points are balanced over GRID x GRID cells of the left chip."""
PARAMETERS = (
    Parameter(
        "max_tie_points",
        "integer",
        1000,
        "tie points kept, balanced over an 8 x 8 grid of the left chip",
        minimum=GRID * GRID,
        maximum=100000,
    ),
)


def run(context: StageContext) -> dict:
    crop = context.inputs["crop"]
    windows = crop_windows(crop)
    per_cell = context.spec["max_tie_points"] // (GRID * GRID)
    shape = chip_shape(crop / "left.tif")
    if max(shape) <= WHOLE_CHIP_PX:
        left, right = read_chip(crop / "left.tif"), read_chip(crop / "right.tif")
        xy_left, xy_right, found = tie_points(left, right, per_cell)
    else:
        xy_left, xy_right, found = patch_tie_points(crop, shape, per_cell, context)
    left_ls = np.column_stack(windows["left"].to_image(xy_left[:, 0], xy_left[:, 1]))
    right_ls = np.column_stack(windows["right"].to_image(xy_right[:, 0], xy_right[:, 1]))
    save_arrays(context.out / "tiepoints.npz", left=left_ls, right=right_ls)
    return {
        "keypoint_matches": found["ratio"],
        "after_ransac": found["ransac"],
        "tie_points": len(left_ls),
        **({"patches": found["patches"]} if "patches" in found else {}),
    }


WHOLE_CHIP_PX = 3072
"""Chips up to this size (px, longest side) are matched whole; larger ones by patches."""
PATCH_PX = 1024
"""Side of the left chip patches a large window's tie points are matched in: one centred
in each cell of side ``PATCH_STEP_PX``, so they spread over the whole window."""
PATCH_STEP_PX = 2048
PATCH_KEYPOINTS = MAX_KEYPOINTS // 4
"""Fewest keypoints a patch keeps (it keeps ``candidates`` where that is more: 7 680 for
the default 1 000 tie points): a patch's area is a quarter of a 2 048 px chip's, whose
``MAX_KEYPOINTS`` it would otherwise hold at 4 times the density. With 20 000 keypoints a
patch, the strip preset's match stage took 16.5 s, against 5.5 s with 7 680, for the same
360 tie points (one process, 2026-12-25)."""
COARSE_PX = 1024
"""Longest side of the two chips' coarse match (px), which sends each patch to its right
area: its affine map needs to hold to a few coarse pixels only (the patches' margin)."""
COARSE_KEYPOINTS = 2000
"""Keypoints per chip of the coarse match: its affine map needs no more (on the scale
benchmark's window about 1 000 RANSAC inliers against 3 900 with ``MAX_KEYPOINTS``, the
map's corners within 4 px), and it runs in the job process while the workers wait
(1.0 -> 0.5 s there)."""


def patch_tie_points(
    crop: Path, shape: tuple[int, int], per_cell: int, context: StageContext
) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """Tie points of a chip too large to match whole, in bounded memory: the two chips
    matched at a coarse scale (longest side ``COARSE_PX``) give an affine map from left
    to right chip; then each left patch is matched against the right chip area the map
    sends it to. Chip (x, y) in each chip, balanced over the whole left chip, and counts."""
    factor = int(np.ceil(max(shape) / COARSE_PX))
    coarse = [read_chip_decimated(crop / f"{side}.tif", factor) for side in ("left", "right")]
    c1, c2, _ = tie_points(coarse[0], coarse[1], per_cell, COARSE_KEYPOINTS)
    affine, _ = cv2.estimateAffine2D(c1 * factor, c2 * factor, ransacReprojThreshold=2 * factor)
    if affine is None:
        raise _too_few(len(c1), after="the coarse match")
    right_shape = chip_shape(crop / "right.tif")
    rows, cols = (int(np.ceil(n / PATCH_STEP_PX)) for n in shape)
    boxes = []
    for r in range(rows):
        for c in range(cols):
            box = _patch_box(r, c, rows, cols, shape)
            boxes.append((box, _mapped_box(affine, box, 2 * factor + 32, right_shape)))
    matched = map_ordered(context, match_patch, boxes, crop, per_cell)
    points = [m for m in matched if m is not None]
    found = {
        "ratio": sum(m[3]["ratio"] for m in points),
        "ransac": sum(m[3]["ransac"] for m in points),
        "patches": len(points),
    }
    if not points:
        raise _too_few(0)
    p1, p2, quality = (np.concatenate([m[k] for m in points]) for k in range(3))
    keep = _balanced(p1, quality, shape, per_cell)
    return p1[keep], p2[keep], found


def match_patch(
    boxes: tuple[tuple[int, ...], tuple[int, ...]], crop: Path, per_cell: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict] | None:
    """Tie points of one left patch against its right area (boxes (x0, y0, x1, y1) chip px):
    chip (x, y) in each chip, their quality and counts; None for a patch without enough
    (in shadow or off the right chip: the other patches spread over the window)."""
    box, right_box = boxes
    try:
        p1, p2, counts = tie_points(
            read_chip_window(crop / "left.tif", box),
            read_chip_window(crop / "right.tif", right_box),
            per_cell,
            max(candidates(per_cell), PATCH_KEYPOINTS),
        )
    except OhrcError:
        return None
    return p1 + box[:2], p2 + right_box[:2], counts.pop("quality"), counts


def _patch_box(r: int, c: int, rows: int, cols: int, shape: tuple[int, int]) -> tuple[int, ...]:
    """The left chip patch (x0, y0, x1, y1) centred in cell (r, c) of a rows x cols grid."""
    cy, cx = (r + 0.5) * shape[0] / rows, (c + 0.5) * shape[1] / cols
    x0 = int(np.clip(cx - PATCH_PX / 2, 0, max(shape[1] - PATCH_PX, 0)))
    y0 = int(np.clip(cy - PATCH_PX / 2, 0, max(shape[0] - PATCH_PX, 0)))
    return x0, y0, min(shape[1], x0 + PATCH_PX), min(shape[0], y0 + PATCH_PX)


def _mapped_box(
    affine: np.ndarray, box: tuple[int, ...], margin: int, shape: tuple[int, int]
) -> tuple[int, ...]:
    """The right chip box covering a left box mapped by ``affine``, grown by ``margin``."""
    x0, y0, x1, y1 = box
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float) @ affine[:, :2].T
    corners += affine[:, 2]
    low, high = np.floor(corners.min(axis=0)) - margin, np.ceil(corners.max(axis=0)) + margin
    return (
        int(max(0, low[0])),
        int(max(0, low[1])),
        int(min(shape[1], max(high[0], 1))),
        int(min(shape[0], max(high[1], 1))),
    )


def tie_points(
    left: np.ndarray, right: np.ndarray, per_cell: int, keypoints: int | None = None
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Matched (x, y) chip coordinates in each chip (OpenCV convention), counts, and each
    kept point's ratio-test quality (``quality``: lower is more distinctive). SIFT keeps
    the strongest ``keypoints`` per chip (default: ``MAX_KEYPOINTS``, or ``candidates``
    where that is more)."""
    cv2.setRNGSeed(RANDOM_SEED)  # RANSAC and FLANN's trees: the same tie points every run
    if keypoints is None:
        keypoints = max(candidates(per_cell), MAX_KEYPOINTS)
    sift = cv2.SIFT.create(nfeatures=keypoints, contrastThreshold=0.01)
    images = [np.clip(chip * 255.0, 0, 255).astype(np.uint8) for chip in (left, right)]
    (kp1, d1), (kp2, d2) = (sift.detectAndCompute(image, None) for image in images)
    if d1 is None or d2 is None or len(kp1) < 2 or len(kp2) < 2:
        raise _too_few(0)
    flann = cv2.FlannBasedMatcher({"algorithm": 1, "trees": 4}, {"checks": 64})
    pairs = flann.knnMatch(d1, d2, k=2)
    good = [
        (m, m.distance / n.distance)
        for m, n in (p for p in pairs if len(p) == 2)
        if m.distance < RATIO * n.distance
    ]
    if len(good) < MIN_MATCHES:
        raise _too_few(len(good))
    p1 = np.array([kp1[m.queryIdx].pt for m, _ in good], dtype=np.float64)
    p2 = np.array([kp2[m.trainIdx].pt for m, _ in good], dtype=np.float64)
    ratios = np.array([r for _, r in good])
    _, mask = cv2.findFundamentalMat(p1, p2, cv2.FM_RANSAC, RANSAC_PX, 0.999, 5000)
    inliers: np.ndarray = (
        np.asarray(mask).ravel().astype(bool) if mask is not None else np.zeros(len(p1), bool)
    )
    if inliers.sum() < MIN_MATCHES:
        raise _too_few(int(inliers.sum()), after="RANSAC")
    p1, p2, ratios = p1[inliers], p2[inliers], ratios[inliers]
    keep = _balanced(p1, ratios, left.shape, per_cell)
    counts = {"ratio": len(good), "ransac": int(inliers.sum()), "quality": ratios[keep]}
    return p1[keep], p2[keep], counts


def candidates(per_cell: int) -> int:
    """Keypoints a chip or patch keeps for ``per_cell`` tie points in each of its grid's
    cells: 8 candidates for each."""
    return 8 * per_cell * GRID * GRID


def _balanced(
    points: np.ndarray, quality: np.ndarray, shape: tuple[int, int], per_cell: int
) -> np.ndarray:
    """Indices of at most ``per_cell`` points per grid cell, the most distinctive first."""
    cell_x = np.minimum((points[:, 0] * GRID / shape[1]).astype(int), GRID - 1)
    cell_y = np.minimum((points[:, 1] * GRID / shape[0]).astype(int), GRID - 1)
    cells = cell_y * GRID + cell_x
    order = np.lexsort((quality, cells))
    rank = np.empty(len(points), int)
    starts = np.searchsorted(cells[order], np.arange(GRID * GRID))
    rank[order] = np.arange(len(points)) - starts[cells[order]]
    return np.flatnonzero(rank < per_cell)


def _too_few(count: int, after: str = "the ratio test") -> OhrcError:
    return OhrcError(
        f"only {count} tie points after {after} (at least {MIN_MATCHES} needed): "
        "the windows may be textureless, shadowed or not over the same ground; "
        "try a larger or better lit window, or a pair with a closer sun azimuth"
    )
