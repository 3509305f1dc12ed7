"""Affine epipolar rectification of two chips from their tie points.

Over an ROI of a few thousand pixels the two linescan views are close to affine cameras,
whose epipolar lines are parallel: the affine fundamental matrix a x2 + b y2 + c x1 + d y1
+ e = 0, fitted to the tie points by total least squares, gives for each chip the direction
of its epipolar lines. Both chips are turned so that these run along rows and matching
rows coincide; the right chip's column axis is then fitted so that tie points line up, so
the remaining disparity along a row is caused by relief alone and the search stays small.
Coordinates are chip pixels in OpenCV's convention (the first pixel's centre at 0, 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.errors import OhrcError


@dataclass(frozen=True)
class Rectification:
    """Affine maps (2 x 3) from each chip to the rectified frame, the rectified size, and
    the fit's residual row misalignment of the tie points (px)."""

    left: np.ndarray
    right: np.ndarray
    width: int
    height: int
    row_residual_px: float

    def to_chip(
        self, matrix: np.ndarray, u: np.ndarray, v: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Chip (x, y) of rectified (u, v) under one of the two maps."""
        inverse = cv2.invertAffineTransform(matrix)
        return (
            inverse[0, 0] * u + inverse[0, 1] * v + inverse[0, 2],
            inverse[1, 0] * u + inverse[1, 1] * v + inverse[1, 2],
        )

    def as_dict(self) -> dict:
        return {
            "left": self.left.tolist(),
            "right": self.right.tolist(),
            "width": self.width,
            "height": self.height,
            "row_residual_px": self.row_residual_px,
        }

    @classmethod
    def from_dict(cls, data: dict) -> Rectification:
        return cls(
            np.array(data["left"]),
            np.array(data["right"]),
            data["width"],
            data["height"],
            data["row_residual_px"],
        )


def apply(matrix: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Points (N, 2) mapped by an affine 2 x 3 matrix."""
    return xy @ matrix[:, :2].T + matrix[:, 2]


def rectify(
    left_xy: np.ndarray, right_xy: np.ndarray, left_shape: tuple[int, int]
) -> Rectification:
    """The rectification of two chips from matched points (N, 2) in each; the rectified
    frame covers the left chip."""
    if len(left_xy) < 8:
        raise OhrcError(f"rectification needs at least 8 tie points, got {len(left_xy)}")
    means = np.concatenate([right_xy.mean(axis=0), left_xy.mean(axis=0)])
    centred = np.column_stack([right_xy, left_xy]) - means
    a, b, c, d = np.linalg.svd(centred, full_matrices=False)[2][-1]
    e = -float(np.dot([a, b, c, d], means))
    norm_left = np.hypot(c, d)
    # Left: a rotation taking the epipolar direction (d, -c) to +u and the normal to +v.
    left = np.array([[d, -c, 0.0], [c, d, 0.0]]) / norm_left
    v_right = -np.array([a, b, e]) / norm_left  # rows match: v2 = v1 on every epipolar line
    u_left = apply(left, left_xy)[:, 0]
    design = np.column_stack([right_xy, np.ones(len(right_xy))])
    u_right = np.linalg.lstsq(design, u_left, rcond=None)[0]
    right = np.vstack([u_right, v_right])
    if np.linalg.det(right[:, :2]) <= 0:
        raise OhrcError(
            "the tie points do not define a consistent rectification (the right "
            "chip would be mirrored): check the tie points"
        )
    rows = apply(left, left_xy)[:, 1] - apply(right, right_xy)[:, 1]
    h, w = left_shape
    corners = apply(left, np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], float))
    shift = -np.floor(corners.min(axis=0))
    left[:, 2] += shift
    right[:, 2] += shift
    size = np.ceil(corners.max(axis=0) + shift).astype(int) + 1
    return Rectification(left, right, int(size[0]), int(size[1]), float(np.sqrt(np.mean(rows**2))))


def warp(chip: np.ndarray, matrix: np.ndarray, width: int, height: int) -> np.ndarray:
    """The chip resampled (bilinear) into the rectified frame; NaN outside the chip."""
    return cv2.warpAffine(
        chip.astype(np.float32),
        matrix,
        (width, height),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=float("nan"),
    )
