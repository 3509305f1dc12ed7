"""Affine epipolar rectification with the right chip's row correction (pipeline.geometry.rectify)
against a closed-form pair: views related by an affine map plus relief along the epipolar
lines and a smooth row error, as linescan views over a tile are."""

from __future__ import annotations

import numpy as np

from pipeline.geometry.rectify import Rectification, _cubic, apply, rectify, warp_right

SIZE = 2000


def _pair(row_error: float, count: int = 600, seed: int = 2) -> tuple[np.ndarray, ...]:
    """Tie points (left chip (x, y), right chip (x, y)) and their relief disparity (px):
    the true rectified frame is the left chip turned by 30 deg; a right point lies
    ``relief`` columns along its row and ``row_error`` * (a quadratic of its position)
    rows off it; the right chip is an affine image of that frame."""
    rng = np.random.default_rng(seed)
    left = rng.uniform(0, SIZE - 1, (count, 2))
    turn = np.radians(30.0)
    rotation = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    uv = left @ rotation.T
    relief = 40.0 * np.sin(uv[:, 0] / 300.0) * np.cos(uv[:, 1] / 500.0)
    a, b = uv[:, 0] / SIZE, uv[:, 1] / SIZE
    rows = row_error * (0.8 * a * a - 1.1 * a * b + 0.6 * b - 0.3)
    right_uv = np.column_stack([uv[:, 0] + relief + 25.0, uv[:, 1] + rows])
    to_right = np.array([[1.02, 0.05, 130.0], [-0.03, 0.97, -60.0]])
    return left, apply(to_right, right_uv), relief


def test_the_row_correction_puts_every_tie_point_on_its_row() -> None:
    """With a smooth row error of 0.5 px, the affine rows alone leave tie points off their
    rows by a tenth of a pixel or more (the error also tilts the fitted epipolar direction,
    which the relief turns into rows: the shear of both frames takes that out); corrected,
    a tie point's right chip position is found again from its left row and right column
    within 0.01 px."""
    left, right, _ = _pair(row_error=0.5)
    affine_only = rectify(left[:20], right[:20], (SIZE, SIZE))  # too few for a row fit
    assert affine_only.rows == ()
    rect = rectify(left, right, (SIZE, SIZE))
    assert len(rect.rows) == 10 and rect.row_residual_px < 0.005
    left_uv, right_uv = apply(rect.left, left), apply(rect.right, right)
    misfit = np.abs(right_uv[:, 1] - left_uv[:, 1])
    assert misfit.max() > 0.1 and np.sqrt(np.mean(misfit**2)) > 5 * rect.row_residual_px
    x, y = rect.right_to_chip(right_uv[:, 0], left_uv[:, 1])
    assert np.hypot(x - right[:, 0], y - right[:, 1]).max() < 0.01


def test_a_right_point_goes_to_the_rectified_frame_and_back() -> None:
    """Chip to rectified frame (the affine map, then the row correction) and back through
    ``right_to_chip``: the same point to 1e-9 px."""
    left, right, _ = _pair(row_error=0.5)
    rect = rectify(left, right, (SIZE, SIZE))
    u, v = apply(rect.right, right).T
    row = v - rect.row_shift(u, v)  # the left row it matches (the shift barely varies in v)
    for _ in range(3):
        row = v - rect.row_shift(u, row)
    x, y = rect.right_to_chip(u, row)
    assert np.hypot(x - right[:, 0], y - right[:, 1]).max() < 1e-9


def test_without_a_row_error_the_correction_is_nil_and_survives_its_file() -> None:
    left, right, _ = _pair(row_error=0.0)
    rect = rectify(left, right, (SIZE, SIZE))
    u, v = np.meshgrid(np.linspace(0, rect.width, 7), np.linspace(0, rect.height, 5))
    assert np.abs(rect.row_shift(u, v)).max() < 1e-6
    again = Rectification.from_dict(rect.as_dict())
    assert again.rows == rect.rows
    legacy = {k: v for k, v in rect.as_dict().items() if k not in ("rows", "rows_box")}
    assert Rectification.from_dict(legacy).rows == ()  # a tile.json written before rows


def test_beyond_the_tie_points_the_row_correction_is_held_at_their_edge() -> None:
    """Beyond the tie points' extent the correction is that of the extent's edge (a cubic
    extrapolated there reached several pixels at a frame's corner)."""
    left, right, _ = _pair(row_error=0.5)
    rect = rectify(left, right, (SIZE, SIZE))
    u0, v0, u1, v1 = rect.rows_box
    v = np.linspace(v0, v1, 9) * rect.height
    edge = rect.row_shift(np.full(9, u1 * rect.width), v)
    far = rect.row_shift(np.full(9, u1 * rect.width + 5000.0), v)
    np.testing.assert_array_equal(far, edge)
    assert Rectification.from_dict(rect.as_dict()).rows_box == rect.rows_box


def test_the_warped_right_chip_shows_each_tie_point_on_its_left_row() -> None:
    """A right chip of a smooth texture warped into the rectified frame: at a tie point's
    left row and right column it holds the texture of the tie point's right position,
    Lanczos (the sharp resampling) closer than bilinear; with a hole of no data, the sharp
    frame has data wherever the bilinear one has."""
    left, right, _ = _pair(row_error=0.5, count=300)
    rect = rectify(left, right, (SIZE, SIZE))
    ys, xs = np.mgrid[0:SIZE, 0:SIZE].astype(np.float32)
    texture = np.sin(xs / 7.0) + np.cos(ys / 5.0)  # smooth: bilinear is exact to 1e-3
    flat = np.zeros((rect.height, rect.width), np.float32)
    u = apply(rect.right, right)[:, 0]
    v = apply(rect.left, left)[:, 1]
    column, row = np.rint(u).astype(int), np.rint(v).astype(int)
    inside = (column >= 0) & (column < rect.width) & (row >= 0) & (row < rect.height)
    x, y = rect.right_to_chip(column[inside].astype(float), row[inside].astype(float))
    expected = np.sin(x / 7.0) + np.cos(y / 5.0)
    errors = [
        np.nanmax(
            np.abs(
                warp_right(texture, rect, flat, 0.0, sharp)[row[inside], column[inside]] - expected
            )
        )
        for sharp in (False, True)
    ]
    assert errors[1] < errors[0] < 0.01
    texture[100:140, 200:260] = np.nan
    holed = [warp_right(texture, rect, flat, 0.0, sharp) for sharp in (False, True)]
    assert np.array_equal(np.isnan(holed[0]), np.isnan(holed[1]))


def test_the_compiled_row_shift_is_the_fitted_cubic_of_the_clamped_positions() -> None:
    """The row shift (compiled, point by point) against the fit's own design matrix times
    its coefficients, at points inside the tie points' box and beyond it on every side."""
    left, right, _ = _pair(row_error=0.5)
    rect = rectify(left, right, (SIZE, SIZE))
    u0, v0, u1, v1 = rect.rows_box
    rng = np.random.default_rng(3)
    u = rng.uniform(-0.5, 1.5, 500) * rect.width
    v = rng.uniform(-0.5, 1.5, 500) * rect.height
    a = np.clip(u / rect.width, u0, u1)
    b = np.clip(v / rect.height, v0, v1)
    expected = _cubic(a, b) @ np.array(rect.rows)
    np.testing.assert_allclose(rect.row_shift(u, v), expected, rtol=0, atol=1e-12)
    assert rect.row_shift(u.reshape(20, 25), v.reshape(20, 25)).shape == (20, 25)
    assert np.ptp(expected) > 0.1  # the correction is not nil on this pair
