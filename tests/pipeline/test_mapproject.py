"""Map-projected matching (pipeline.matching.mapproject) against closed-form disparities."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter, map_coordinates

from pipeline.geometry.rectify import Rectification, warp_right
from pipeline.matching.dense import dense_disparity
from pipeline.matching.mapproject import (
    LATTICE_PX,
    _bilinear,
    prior_disparity,
    residual_range,
    surface_points,
    total_disparity,
)

H, W = 256, 384
RADIUS = 4


def _texture(seed: int = 3) -> np.ndarray:
    """A band-limited random texture, larger than the images (sampled by coordinates)."""
    field = gaussian_filter(np.random.default_rng(seed).normal(size=(H + 64, 3 * W)), 1.2)
    return (field - field.min()) / np.ptp(field)


def _sample(texture: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return map_coordinates(texture, [y + 32, x + 32], order=3, mode="nearest").astype(np.float32)


def _identity() -> Rectification:
    same = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    return Rectification(same, same.copy(), W, H, 0.0)


def _ridge(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Disparity of a steep ridge (levels), rounded over 20 px: on its flanks the views'
    stretch differs by +-45 %."""
    return 20.0 + 0.45 * np.hypot(x - W / 2, 20.0) - 0.1 * y


def _pair(disparity) -> tuple[np.ndarray, np.ndarray]:
    """Left and right images where left (x, y) shows at right (x + disparity(x, y), y):
    the right image sampled by inverting x -> x + d along each row."""
    texture = _texture()
    ys, xs = np.mgrid[0:H, 0:W].astype(float)
    left = _sample(texture, xs, ys)
    fine = np.linspace(-40, W + 40, 40 * (W + 80))
    right_x = np.arange(W + 200, dtype=float)
    source = np.empty((H, W + 200))
    for row in range(H):
        source[row] = np.interp(right_x, fine + disparity(fine, row), fine)
    right = _sample(texture, source, np.broadcast_to(ys[:, :1], source.shape))
    return left, right


def _ties(disparity, count: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """Tie points spread over the left image and around it (as a tile's are: the tile's
    own and those within half a tile), about one every 30 px, with their right positions."""
    rng = np.random.default_rng(5)
    box = np.array([[-30, -30], [W + 130, -30], [W + 130, H + 30], [-30, H + 30]], float)
    spread = np.column_stack([rng.uniform(-30, W + 130, count), rng.uniform(-30, H + 30, count)])
    left = np.concatenate([box, spread])
    right = left + np.column_stack([disparity(left[:, 0], left[:, 1]), np.zeros(len(left))])
    return left, right


def test_the_prior_is_the_tie_points_surface_and_the_warp_undoes_it() -> None:
    """A planar disparity is reproduced by the surface of its tie points; the right view
    warped through it shows the left image, and level 0 gives back the prior."""

    def plane(x, y):
        return 12.0 + 0.3 * x - 0.05 * y

    left, right = _pair(plane)
    rect = _identity()
    prior = prior_disparity(*surface_points(rect, *_ties(plane)), H, W + 40)
    ys, xs = np.mgrid[0:H, 0 : W + 40].astype(float)
    inner = (slice(48, H - 48), slice(48, W - 48))  # the smoothing's reach from the edges
    assert np.abs(prior - plane(xs, ys))[inner].max() < 0.01
    warped = warp_right(right, rect, prior, 0)
    difference = np.abs(warped[:, :W][inner] - left[inner])
    assert difference.max() < 0.05 and difference.mean() < 0.005  # bilinear resampling
    back = total_disparity(np.zeros((H, W), np.float32), prior, 0)
    np.testing.assert_allclose(back[inner], plane(xs[:, :W], ys[:, :W])[inner], atol=0.01)


@pytest.mark.parametrize("subpixel", ["parabola", "lucas-kanade"])
def test_a_steep_ridge_matches_once_map_projected(subpixel: str) -> None:
    """Both flanks of a ridge are stretched by 45 % between the views: square windows
    lose most of them; through the tie points' surface they match to a tenth of a pixel."""
    left, right = _pair(_ridge)
    rect = _identity()
    levels = 96
    ys, xs = np.mgrid[0:H, 0:W].astype(float)
    truth = _ridge(xs, ys)
    inner = (slice(RADIUS + 2, H - RADIUS - 2), slice(RADIUS + 2, W - RADIUS - 2))

    plain, _ = dense_disparity(
        left, right, levels, matcher="ncc", radius=RADIUS, min_score=0.7, subpixel=subpixel
    )
    points = surface_points(rect, *_ties(_ridge))
    first, residual = residual_range(*points, 6)
    assert residual < levels / 2
    prior = prior_disparity(*points, H, W + residual + 2 * RADIUS)
    warped = warp_right(right, rect, prior, first)
    levels_found, _ = dense_disparity(
        left, warped, residual, matcher="ncc", radius=RADIUS, min_score=0.7, subpixel=subpixel
    )
    projected = total_disparity(levels_found, prior, first)

    plain_valid = np.isfinite(plain[inner]).mean()
    projected_valid = np.isfinite(projected[inner]).mean()
    error = (projected - truth)[inner]
    error = error[np.isfinite(error)]
    assert plain_valid < 0.6
    assert projected_valid > 0.95
    assert np.median(np.abs(error)) < 0.1


def test_the_total_disparity_reads_the_prior_where_the_match_landed() -> None:
    """Levels k found against the right view warped through a prior linear along its rows
    give first + k + prior(u + k) (closed form), the prior's ends held beyond them, and
    NaN where no level was found."""
    rng = np.random.default_rng(5)
    width = W + 40
    u = np.arange(width, dtype=np.float64)
    rows = np.arange(H, dtype=np.float64)[:, None]
    prior = (0.25 * u[None, :] - 3.0 + 0.01 * rows).astype(np.float32)
    levels = rng.uniform(-12, 12, (H, W)).astype(np.float32)
    levels[rng.random((H, W)) < 0.2] = np.nan
    at = np.clip(np.arange(W)[None, :] + levels.astype(np.float64), 0, width - 1)
    expected = -7 + levels + (0.25 * at - 3.0 + 0.01 * rows)
    total = total_disparity(levels, prior, -7)
    assert total.dtype == np.float32
    np.testing.assert_array_equal(np.isnan(total), np.isnan(levels))
    np.testing.assert_allclose(total, expected, atol=1e-4, equal_nan=True)
    assert (np.arange(W)[None, :] + levels < 0).any()  # the clamped start is exercised


def test_the_lattice_is_read_bilinearly_between_its_nodes() -> None:
    """A lattice sampling a bilinear function f(u, v) = a + b u + c v + e u v at nodes
    every ``LATTICE_PX`` px gives f at every pixel (closed form: bilinear interpolation is
    exact on it), the nodes' own values at the nodes, for sizes that are and are not a
    multiple of the spacing."""
    for height, width in ((64, 96), (61, 7)):
        nodes_v = np.arange(0, height + LATTICE_PX, LATTICE_PX, dtype=np.float64)
        nodes_u = np.arange(0, width + LATTICE_PX, LATTICE_PX, dtype=np.float64)

        def f(u: np.ndarray, v: np.ndarray) -> np.ndarray:
            return 3.0 + 0.5 * u - 0.25 * v + 0.01 * u * v

        lattice = f(*np.meshgrid(nodes_u, nodes_v))
        pixels = _bilinear(lattice, height, width)
        assert pixels.dtype == np.float32 and pixels.shape == (height, width)
        u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
        np.testing.assert_allclose(pixels, f(u, v), rtol=1e-6, atol=1e-5)
        np.testing.assert_array_equal(
            pixels[::LATTICE_PX, ::LATTICE_PX],
            lattice[: len(range(0, height, LATTICE_PX)), : len(range(0, width, LATTICE_PX))].astype(
                np.float32
            ),
        )
