"""Affine epipolar rectification of two chips from their tie points.

Over an ROI of a few thousand pixels the two linescan views are close to affine cameras,
whose epipolar lines are parallel: the affine fundamental matrix a x2 + b y2 + c x1 + d y1
+ e = 0, fitted to the tie points by total least squares, gives for each chip the direction
of its epipolar lines. Both chips are turned so that these run along rows and matching
rows coincide; the right chip's column axis is then fitted so that tie points line up, so
the remaining disparity along a row is caused by relief alone and the search stays small.
What the affine model leaves (the views are not exactly affine) is taken out with the tie
points too: a shear of both frames' rows, then a smooth row correction of the right chip
(``Rectification.row_shift``), so that true matches lie on the same row to a few
hundredths of a pixel. Coordinates are chip pixels in OpenCV's convention (the first
pixel's centre at 0, 0).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import cv2
import numba
import numpy as np

from pipeline.errors import OhrcError


@dataclass(frozen=True)
class Rectification:
    """Affine maps (2 x 3) from each chip to the rectified frame, the rectified size, the
    tie points' residual row misalignment (px, after the row correction), and the right
    chip's row correction: coefficients of a cubic in (u / width, v / height) giving the
    rows (px) by which a right point lies off its affine row (``row_shift``; none when
    empty). Over a tile the two linescan views are close to, not exactly, affine: on the
    synthetic benchmark (``ohrc bench stereo``) the rows of true matches strayed 0.22 px
    (std) from the affine model, 0.06 px once sheared and corrected by a quadratic, 0.026 px
    by the cubic; a window matched across rows that do not coincide finds its column off
    on slanted texture (the matcher's error against the truth: 0.250, 0.208, 0.204 px)."""

    left: np.ndarray
    right: np.ndarray
    width: int
    height: int
    row_residual_px: float
    rows: tuple[float, ...] = ()
    rows_box: tuple[float, ...] = ()

    def row_shift(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Rows (px) the right point matching left rectified row ``v`` lies below it, at
        right rectified column ``u``; beyond ``rows_box`` (u0, v0, u1, v1: the tie points'
        extent, over width and height) that of its nearest point on the box's edge, as a
        cubic does not hold where no tie point was (seen: 7 px at a frame's corner)."""
        u, v = np.broadcast_arrays(np.asarray(u, np.float64), np.asarray(v, np.float64))
        if not self.rows:
            return np.zeros(u.shape)
        shift = _row_shifts(
            u.ravel(),
            v.ravel(),
            np.array(self.rows),
            np.array(self.rows_box),
            float(self.width),
            float(self.height),
        )
        return shift.reshape(u.shape)

    def disparities(self, left_xy: np.ndarray, right_xy: np.ndarray) -> np.ndarray:
        """The rectified disparities (levels) of matched chip points (N, 2) in each chip."""
        return apply(self.right, right_xy)[:, 0] - apply(self.left, left_xy)[:, 0]

    def right_to_chip(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Right chip (x, y) of the point matching left rectified row ``v`` at right
        rectified column ``u`` (the row correction applied)."""
        return self.to_chip(self.right, u, v + self.row_shift(u, v))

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
            "rows": list(self.rows),
            "rows_box": list(self.rows_box),
        }

    @classmethod
    def from_dict(cls, data: dict) -> Rectification:
        return cls(
            np.array(data["left"]),
            np.array(data["right"]),
            data["width"],
            data["height"],
            data["row_residual_px"],
            tuple(data.get("rows", ())),
            tuple(data.get("rows_box", ())),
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
    if len(left_xy) >= MIN_ROW_FIT:
        _shear_rows(left, right, apply(left, left_xy), apply(right, right_xy))
    h, w = left_shape
    corners = apply(left, np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], float))
    shift = -np.floor(corners.min(axis=0))
    left[:, 2] += shift
    right[:, 2] += shift
    size = np.ceil(corners.max(axis=0) + shift).astype(int) + 1
    width, height = int(size[0]), int(size[1])
    left_uv, right_uv = apply(left, left_xy), apply(right, right_xy)
    rows, box, residual = _row_correction(left_uv, right_uv, width, height)
    return Rectification(left, right, width, height, residual, rows, box)


MIN_ROW_FIT = 30
"""Fewest tie points the right chip's row correction is fitted to (else none)."""


def _cubic_terms(u: np.ndarray, v: np.ndarray) -> Iterator[np.ndarray]:
    """The terms 1, u, v, u^2, u v, v^2, u^3, u^2 v, u v^2, v^3, one after the other."""
    yield np.ones(np.broadcast(u, v).shape)
    for degree in (1, 2, 3):
        for power in range(degree, -1, -1):
            yield u**power * v ** (degree - power)


@numba.njit(cache=True)
def _row_shifts(
    u: np.ndarray,
    v: np.ndarray,
    rows: np.ndarray,
    box: np.ndarray,
    width: float,
    height: float,
) -> np.ndarray:
    """``Rectification.row_shift`` of points (u, v) (1-D, rectified px): the cubic
    ``rows`` (terms in the order of ``_cubic_terms``) in (u / width, v / height), each
    clamped to the box (u0, v0, u1, v1, over width and height).
    Compiled: in numpy, the ten terms' temporaries of a tile's frame made this the
    stereo stage's costliest step (1.7 of 6.1 s on a tile of the strip preset)."""
    shift = np.empty(u.size)
    for i in range(u.size):
        a = min(max(u[i] / width, box[0]), box[2])
        b = min(max(v[i] / height, box[1]), box[3])
        aa, bb = a * a, b * b
        shift[i] = (
            rows[0]
            + rows[1] * a
            + rows[2] * b
            + rows[3] * aa
            + rows[4] * (a * b)
            + rows[5] * bb
            + rows[6] * (aa * a)
            + rows[7] * (aa * b)
            + rows[8] * (a * bb)
            + rows[9] * (bb * b)
        )
    return shift


def _cubic(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The cubic's terms of each point (..., 10), in the order of ``_cubic_terms``."""
    return np.stack(list(_cubic_terms(u, v)), axis=-1)


def _shear_rows(
    left: np.ndarray, right: np.ndarray, left_uv: np.ndarray, right_uv: np.ndarray
) -> None:
    """Turn both maps' rows (in place) by the shear that takes the tie points' row misfit's
    dependence on their disparity out: a fitted epipolar direction a little off (the views
    are not exactly affine) puts a point of disparity d off its row by a multiple of d,
    which no correction in the right chip's position alone can remove (the disparity is
    what is searched). Fitted together with the cubic of ``_row_correction``."""
    off = right_uv[:, 1] - left_uv[:, 1]
    scale = max(float(np.ptp(right_uv)), 1.0)
    design = np.column_stack(
        [_cubic(right_uv[:, 0] / scale, left_uv[:, 1] / scale), right_uv[:, 0] - left_uv[:, 0]]
    )
    per_level = float(np.linalg.lstsq(design, off, rcond=None)[0][-1])
    for matrix in (left, right):
        matrix[1] -= per_level * matrix[0]


def _row_correction(
    left_uv: np.ndarray, right_uv: np.ndarray, width: int, height: int
) -> tuple[tuple[float, ...], tuple[float, ...], float]:
    """The cubic row correction of the right chip fitted by least squares to the tie
    points' rows (rectified (u, v) (N, 2) in each frame of ``width`` x ``height`` px), the
    fit repeated without those beyond 3 sigma; the extent it holds over (``rows_box``); and
    the tie points' RMS row misalignment left by it (px). None with too few tie points."""
    off = right_uv[:, 1] - left_uv[:, 1]
    if len(off) < MIN_ROW_FIT:
        return (), (), float(np.sqrt(np.mean(off**2)))
    u, v = right_uv[:, 0] / width, left_uv[:, 1] / height
    design = _cubic(u, v)
    keep = np.ones(len(off), bool)
    for _ in range(2):
        coefficients = np.linalg.lstsq(design[keep], off[keep], rcond=None)[0]
        misfit = off - design @ coefficients
        keep = np.abs(misfit) <= 3 * max(float(np.std(misfit[keep])), 1e-6)
    box = (float(u.min()), float(v.min()), float(u.max()), float(v.max()))
    residual = float(np.sqrt(np.mean(misfit[keep] ** 2)))
    return tuple(float(c) for c in coefficients), box, residual


def warp_right(
    right: np.ndarray, rect: Rectification, shift: np.ndarray, first: float, sharp: bool = False
) -> np.ndarray:
    """The right chip resampled (``_resampled``, NaN outside it) so that column u of row v holds
    the right point matching left rectified row v at rectified column u + shift(v, u) +
    first (``shift``: float32 levels, the rectified height by the width wanted): a match at
    level k is the disparity shift + first + k. With ``shift`` 0 and ``first`` the search's
    first level this is the rectified right chip the search compares."""
    h, w = shift.shape
    columns = np.arange(w, dtype=np.float64)[None, :] + first

    def positions(top: int, bottom: int) -> tuple[np.ndarray, np.ndarray]:
        u = columns + shift[top:bottom]
        v = np.broadcast_to(np.arange(top, bottom, dtype=np.float64)[:, None], u.shape)
        return rect.right_to_chip(u, v)

    return _resampled(right, h, w, positions, sharp)


def warp(
    chip: np.ndarray, matrix: np.ndarray, width: int, height: int, sharp: bool = False
) -> np.ndarray:
    """The chip resampled (``_resampled``) into the rectified frame; NaN outside the chip. The
    chip position of every pixel is computed here, not by OpenCV's ``warpAffine``, whose
    fixed-point positions depend on how its threads split the rows (the same job gave
    other bits in a Dask worker than in the job's process)."""
    inverse = cv2.invertAffineTransform(matrix)
    u = np.arange(width, dtype=np.float64)[None, :]

    def positions(top: int, bottom: int) -> tuple[np.ndarray, np.ndarray]:
        v = np.arange(top, bottom, dtype=np.float64)[:, None]
        return (
            inverse[0, 0] * u + inverse[0, 1] * v + inverse[0, 2],
            inverse[1, 0] * u + inverse[1, 1] * v + inverse[1, 2],
        )

    return _resampled(chip, height, width, positions, sharp)


BAND_ROWS = 256
"""Rows of the rectified frame whose chip positions are computed at a time (the positions
of a whole 2 900 px frame, float64 with the row correction's terms, took 1.3 GB)."""


def _resampled(
    chip: np.ndarray,
    height: int,
    width: int,
    positions: Callable[[int, int], tuple[np.ndarray, np.ndarray]],
    sharp: bool,
) -> np.ndarray:
    """A ``height`` x ``width`` frame sampled from the chip at ``positions(top, bottom)``
    (chip (x, y) of the frame's rows top .. bottom - 1), band by band: bilinear, or
    ``sharp``: Lanczos (8 x 8 samples, OpenCV's) wherever its samples hold data and
    bilinear next to no data; NaN elsewhere. Bilinear smooths a sample by an amount that
    varies with its fraction, so two chips resampled at other fractions differ in
    sharpness from place to place; the matchers take bilinear chips, the sub-pixel fit on
    the images sharp ones. On the stereo benchmark's pair (``ohrc bench stereo``, the
    affine step fitted on bilinear chips against sharp ones, the same matches): the
    disparity's error against the truth 0.1225 -> 0.1172 px (NMAD). Matching sharp chips
    too lost matches: their NCC is a little lower, and on the paper preset's polar
    region 1 (12 deg sun) stereo coverage fell from 77.7 to 73.0 %, around shadows.
    OpenCV's bicubic (a = -0.75) is less exact than bilinear on smooth texture. Lanczos
    costs 0.23 s per 8 Mpx frame, bilinear 0.014 s."""
    out = np.empty((height, width), np.float32)
    source = chip.astype(np.float32)
    kinds = (cv2.INTER_LANCZOS4, cv2.INTER_LINEAR) if sharp else (cv2.INTER_LINEAR,)
    for top in range(0, height, BAND_ROWS):
        bottom = min(top + BAND_ROWS, height)
        x, y = (values.astype(np.float32) for values in positions(top, bottom))
        bands = [
            cv2.remap(source, x, y, kind, borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan"))
            for kind in kinds
        ]
        out[top:bottom] = np.where(np.isnan(bands[0]), bands[-1], bands[0])
    return out
