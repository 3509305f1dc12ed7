"""Stage match: SIFT tie points between the two chips, ratio test, RANSAC, balanced in space.

Tie points are saved in full-image CSM coordinates (line, sample; pixel centres at .5).
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.errors import OhrcError
from pipeline.parameters import Parameter
from pipeline.stage import StageContext
from pipeline.stages.chips import crop_windows, read_chip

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
    left, right = read_chip(crop / "left.tif"), read_chip(crop / "right.tif")
    windows = crop_windows(crop)
    per_cell = context.spec["max_tie_points"] // (GRID * GRID)
    xy_left, xy_right, found = tie_points(left, right, per_cell)
    left_ls = np.column_stack(windows["left"].to_image(xy_left[:, 0], xy_left[:, 1]))
    right_ls = np.column_stack(windows["right"].to_image(xy_right[:, 0], xy_right[:, 1]))
    np.savez(context.out / "tiepoints.npz", left=left_ls, right=right_ls)
    return {
        "keypoint_matches": found["ratio"],
        "after_ransac": found["ransac"],
        "tie_points": len(left_ls),
    }


def tie_points(
    left: np.ndarray, right: np.ndarray, per_cell: int
) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """Matched (x, y) chip coordinates in each chip (OpenCV convention), and counts."""
    cv2.setRNGSeed(RANDOM_SEED)  # RANSAC and FLANN's trees: the same tie points every run
    sift = cv2.SIFT.create(
        nfeatures=max(8 * per_cell * GRID * GRID, MAX_KEYPOINTS), contrastThreshold=0.01
    )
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
    _, inliers = cv2.findFundamentalMat(p1, p2, cv2.FM_RANSAC, RANSAC_PX, 0.999, 5000)
    inliers = inliers.ravel().astype(bool) if inliers is not None else np.zeros(len(p1), bool)
    if inliers.sum() < MIN_MATCHES:
        raise _too_few(int(inliers.sum()), after="RANSAC")
    p1, p2, ratios = p1[inliers], p2[inliers], ratios[inliers]
    keep = _balanced(p1, ratios, left.shape, per_cell)
    return p1[keep], p2[keep], {"ratio": len(good), "ransac": int(inliers.sum())}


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
